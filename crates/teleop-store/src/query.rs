//! Where a feedback's intended action came from, and the ask-for-help
//! queries that produced some of them.
//!
//! The paper's monitor flags a step when `U_t > beta` (its Eq. for the
//! uncertainty monitor) so the robot can stop and ask the person what they
//! meant. A client that does ask sends the answer with that step's feedback
//! ([`QueryAnswer`]); the step log keeps, for every step, whether the
//! intended action was the robot's own, the person's standing choice or a
//! query's answer ([`IntentSource`]), and each query's answer and cost in
//! seconds, so the count, rate and cost of queries per session can be read
//! back (`GET /v1/sessions/{id}/queries`).

use serde::{Deserialize, Serialize};

use crate::error::{Error, Result};

/// Where the intended action of a feedback came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Deserialize, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum IntentSource {
    /// The robot's decided action, accepted as it was.
    Decided,
    /// The person's own standing choice (e.g. the goal they said they head for).
    Person,
    /// The person's answer to an ask-for-help query, at the step that asked
    /// or a later one it still holds for.
    Query,
}

impl IntentSource {
    /// The name in JSON and in the database.
    pub fn name(self) -> &'static str {
        match self {
            IntentSource::Decided => "decided",
            IntentSource::Person => "person",
            IntentSource::Query => "query",
        }
    }

    /// The source named `name` (its JSON and database name).
    pub fn from_name(name: &str) -> Option<Self> {
        [Self::Decided, Self::Person, Self::Query]
            .into_iter()
            .find(|s| s.name() == name)
    }
}

/// The answer to the query raised at this step, sent with its feedback.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize, utoipa::ToSchema)]
#[serde(deny_unknown_fields)]
pub struct QueryAnswer {
    /// What the person answered, in the task's terms: `goal:blue`,
    /// `grasp:handle`, `move:left`, `show-me`; 1 to 64 characters
    /// ([`MAX_ANSWER_LEN`]) from `A-Z a-z 0-9 : - _ .`.
    #[schema(min_length = 1, max_length = 64, pattern = r"^[A-Za-z0-9:._-]{1,64}$")]
    pub answer: String,
    /// Seconds from showing the question to the answer (the query's cost, as
    /// the label page times a labeling query), in `[0, 86400]`
    /// ([`MAX_QUERY_SECONDS`]).
    #[schema(minimum = 0, maximum = 86400)]
    pub seconds: f64,
}

/// Longest [`QueryAnswer::answer`].
pub const MAX_ANSWER_LEN: usize = 64;
/// Longest [`QueryAnswer::seconds`]: a day.
pub const MAX_QUERY_SECONDS: f64 = 86_400.0;

/// What the step log records about a feedback's origin, checked.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct StepOrigin {
    source: Option<IntentSource>,
    query: Option<QueryAnswer>,
}

impl StepOrigin {
    /// Checks a feedback's `source` and `query`: an answer implies (and
    /// needs) the source `query`; its text and seconds must be in range.
    pub fn new(source: Option<IntentSource>, query: Option<QueryAnswer>) -> Result<Self> {
        let Some(q) = query else {
            return Ok(Self {
                source,
                query: None,
            });
        };
        if source.is_some_and(|s| s != IntentSource::Query) {
            return Err(Error::InvalidRequest {
                reason: "a feedback that answers a query has the source \"query\"",
            });
        }
        let allowed = |c: char| c.is_ascii_alphanumeric() || matches!(c, ':' | '-' | '_' | '.');
        if q.answer.is_empty() || q.answer.len() > MAX_ANSWER_LEN || !q.answer.chars().all(allowed)
        {
            return Err(Error::InvalidRequest {
                reason: "query.answer must be 1 to 64 characters from A-Z a-z 0-9 : - _ .",
            });
        }
        if !(q.seconds.is_finite() && (0.0..=MAX_QUERY_SECONDS).contains(&q.seconds)) {
            return Err(Error::InvalidRequest {
                reason: "query.seconds must be finite, in [0, 86400]",
            });
        }
        Ok(Self {
            source: Some(IntentSource::Query),
            query: Some(q),
        })
    }

    /// Where the intended action came from (`None`: the client did not say).
    pub fn source(&self) -> Option<IntentSource> {
        self.source
    }

    /// The query answered at this step, if one was.
    pub fn query(&self) -> Option<&QueryAnswer> {
        self.query.as_ref()
    }
}

/// One query in a session's log.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct LoggedQuery {
    /// The step that asked.
    pub t: u64,
    /// Whether that step was flagged (`U_t > beta`).
    pub flagged: bool,
    /// The answer.
    pub answer: String,
    /// Seconds from question to answer.
    pub seconds: f64,
}

/// How many of a session's steps took their intended action from each source.
#[derive(Debug, Clone, Default, PartialEq, Eq, Serialize, utoipa::ToSchema)]
pub struct SourceCounts {
    /// The robot's decided action.
    pub decided: u64,
    /// The person's standing choice.
    pub person: u64,
    /// A query's answer.
    pub query: u64,
    /// Not stated by the client.
    pub unstated: u64,
}

impl SourceCounts {
    /// Counts `n` steps whose logged source is `name` (`None`, or a name
    /// this build does not know: unstated).
    pub(crate) fn add(&mut self, name: Option<&str>, n: u64) {
        let slot = match name.and_then(IntentSource::from_name) {
            Some(IntentSource::Decided) => &mut self.decided,
            Some(IntentSource::Person) => &mut self.person,
            Some(IntentSource::Query) => &mut self.query,
            None => &mut self.unstated,
        };
        *slot += n;
    }
}

/// `GET /v1/sessions/{id}/queries`: the session's ask-for-help queries.
#[derive(Debug, Clone, PartialEq, Serialize, utoipa::ToSchema)]
pub struct QueriesReply {
    /// Session id.
    pub session: i64,
    /// Acknowledged steps.
    pub steps: u64,
    /// Flagged steps among them.
    pub flagged: u64,
    /// Queries asked (and answered).
    pub count: u64,
    /// Queries per step (`null` before the first step).
    pub rate: Option<f64>,
    /// Mean seconds per query (`null` without a query).
    pub seconds_per_query: Option<f64>,
    /// Median seconds per query (`null` without a query).
    pub median_seconds: Option<f64>,
    /// Where each step's intended action came from.
    pub sources: SourceCounts,
    /// The queries, oldest first (at most the last [`MAX_LISTED_QUERIES`]).
    pub queries: Vec<LoggedQuery>,
}

/// Most queries listed in a [`QueriesReply`] (the counts cover them all).
pub const MAX_LISTED_QUERIES: usize = 1000;

/// The reply for these counts and queries (`all_seconds`: every query's,
/// for the mean and median).
pub(crate) fn summarize(
    session: i64,
    steps: u64,
    flagged: u64,
    sources: SourceCounts,
    all_seconds: &[f64],
    queries: Vec<LoggedQuery>,
) -> QueriesReply {
    let count = all_seconds.len() as u64;
    let (mean, median) = if all_seconds.is_empty() {
        (None, None)
    } else {
        let mut s = all_seconds.to_vec();
        s.sort_by(f64::total_cmp);
        let n = s.len();
        let median = if n % 2 == 1 {
            s[n / 2]
        } else {
            (s[n / 2 - 1] + s[n / 2]) / 2.0
        };
        (Some(s.iter().sum::<f64>() / n as f64), Some(median))
    };
    QueriesReply {
        session,
        steps,
        flagged,
        count,
        rate: (steps > 0).then(|| count as f64 / steps as f64),
        seconds_per_query: mean,
        median_seconds: median,
        sources,
        queries,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn answer(a: &str, s: f64) -> Option<QueryAnswer> {
        Some(QueryAnswer {
            answer: a.into(),
            seconds: s,
        })
    }

    #[test]
    fn an_answer_implies_the_query_source_and_is_checked() {
        let o = StepOrigin::new(None, answer("goal:blue", 2.5)).unwrap();
        assert_eq!(o.source(), Some(IntentSource::Query));
        assert!(StepOrigin::new(Some(IntentSource::Decided), answer("goal:blue", 1.0)).is_err());
        for bad in ["", "goal blue", "ä", &"x".repeat(65), "a\nb"] {
            assert!(StepOrigin::new(None, answer(bad, 1.0)).is_err(), "{bad:?}");
        }
        for s in [-1.0, f64::NAN, f64::INFINITY, 86_401.0] {
            assert!(StepOrigin::new(None, answer("show-me", s)).is_err(), "{s}");
        }
        let plain = StepOrigin::new(Some(IntentSource::Person), None).unwrap();
        assert_eq!(
            (plain.source(), plain.query()),
            (Some(IntentSource::Person), None)
        );
    }

    #[test]
    fn summaries_give_rate_mean_and_median() {
        let r = summarize(
            1,
            10,
            4,
            SourceCounts::default(),
            &[1.0, 3.0, 8.0],
            Vec::new(),
        );
        assert_eq!(r.count, 3);
        assert_eq!(r.rate, Some(0.3));
        assert_eq!(r.seconds_per_query, Some(4.0));
        assert_eq!(r.median_seconds, Some(3.0));
        let none = summarize(1, 0, 0, SourceCounts::default(), &[], Vec::new());
        assert_eq!((none.rate, none.seconds_per_query), (None, None));
    }

    #[test]
    fn source_names_round_trip() {
        for s in [
            IntentSource::Decided,
            IntentSource::Person,
            IntentSource::Query,
        ] {
            assert_eq!(IntentSource::from_name(s.name()), Some(s));
            assert_eq!(serde_json::to_value(s).unwrap(), s.name());
        }
    }
}
