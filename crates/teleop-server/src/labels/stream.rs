//! The passes over a label save's body: one label at a time, never the whole array.

use std::borrow::Cow;
use std::fmt::Write as _;
use std::io::Write;
use std::path::PathBuf;

use serde::de::{self, DeserializeSeed, IgnoredAny, MapAccess, SeqAccess, Visitor};
use serde::{Deserialize, Deserializer};
use teleop_data::{COST_COLUMNS, Dims, TransitionsWriter};

use super::problem::{LabelProblem, MAX_PERSON_LEN};
use super::{ID_COLUMNS, MAX_ID_LEN, MAX_SOURCE_LEN, refused};
use crate::error::{Error, Result};
use teleop_store::names::check_name;

/// One labelled query of the label page. `group` and `traj` borrow from the body when they
/// hold no escapes.
#[derive(Debug, Deserialize)]
pub(super) struct Label<'a> {
    #[serde(default, borrow)]
    group: Cow<'a, str>,
    #[serde(default, borrow)]
    traj: Cow<'a, str>,
    t: u64,
    state: Vec<f64>,
    /// The joystick position the person clicked.
    input: Vec<f64>,
    /// The recorded (intended) action.
    action: Vec<f64>,
    #[serde(default)]
    next_state: Vec<f64>,
    /// Seconds from showing the motion to the click.
    seconds: f64,
}

/// What one pass over the body does with each label.
pub(super) trait Labels {
    fn label(&mut self, index: usize, label: Label<'_>) -> Result<()>;
}

/// The pass that reads `person` and `source` only: it is given no labels (the array is
/// skipped unparsed).
struct Skip;

impl Labels for Skip {
    fn label(&mut self, _: usize, _: Label<'_>) -> Result<()> {
        Ok(())
    }
}

/// The request object, visited once per pass: `person` and `source` kept, `labels` handed
/// one by one to the pass (or skipped unparsed), other keys ignored.
struct Request<'p, L> {
    labels: Option<&'p mut L>,
    /// The pass's own error, which stopped the parser.
    stop: &'p mut Option<Error>,
}

#[derive(Default)]
pub(super) struct Meta {
    person: Option<String>,
    source: Option<String>,
    labels: bool,
}

impl<'de, L: Labels> DeserializeSeed<'de> for Request<'_, L> {
    type Value = Meta;
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<Meta, D::Error> {
        d.deserialize_map(self)
    }
}

impl<'de, L: Labels> Visitor<'de> for Request<'_, L> {
    type Value = Meta;

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("an object with person, source and labels")
    }

    fn visit_map<A: MapAccess<'de>>(self, mut map: A) -> std::result::Result<Meta, A::Error> {
        let mut meta = Meta::default();
        let mut labels = self.labels;
        while let Some(key) = map.next_key::<Cow<'de, str>>()? {
            let duplicate = || de::Error::custom(format_args!("duplicate field `{key}`"));
            match key.as_ref() {
                "person" if meta.person.is_some() => return Err(duplicate()),
                "source" if meta.source.is_some() => return Err(duplicate()),
                "labels" if meta.labels => return Err(duplicate()),
                "person" => meta.person = Some(map.next_value()?),
                "source" => meta.source = Some(map.next_value()?),
                "labels" => {
                    meta.labels = true;
                    match labels.as_deref_mut() {
                        Some(pass) => map.next_value_seed(Stream {
                            pass,
                            stop: &mut *self.stop,
                        })?,
                        None => {
                            map.next_value::<IgnoredAny>()?;
                        }
                    }
                }
                _ => {
                    map.next_value::<IgnoredAny>()?;
                }
            }
        }
        if meta.person.is_none() {
            return Err(de::Error::missing_field("person"));
        }
        if !meta.labels {
            return Err(de::Error::missing_field("labels"));
        }
        Ok(meta)
    }
}

/// The `labels` array, one label at a time.
struct Stream<'p, L> {
    pass: &'p mut L,
    stop: &'p mut Option<Error>,
}

impl<'de, L: Labels> DeserializeSeed<'de> for Stream<'_, L> {
    type Value = ();
    fn deserialize<D: Deserializer<'de>>(self, d: D) -> std::result::Result<(), D::Error> {
        d.deserialize_seq(self)
    }
}

impl<'de, L: Labels> Visitor<'de> for Stream<'_, L> {
    type Value = ();

    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("an array of labels")
    }

    fn visit_seq<A: SeqAccess<'de>>(self, mut seq: A) -> std::result::Result<(), A::Error> {
        let mut index = 0;
        while let Some(label) = seq.next_element::<Label<'de>>()? {
            if let Err(e) = self.pass.label(index, label) {
                *self.stop = Some(e);
                return Err(de::Error::custom("stopped"));
            }
            index += 1;
        }
        Ok(())
    }
}

/// Runs one pass over `body`.
pub(super) fn pass<L: Labels>(body: &[u8], labels: Option<&mut L>) -> Result<Meta> {
    let mut stop = None;
    let mut d = serde_json::Deserializer::from_slice(body);
    let parsed = Request {
        labels,
        stop: &mut stop,
    }
    .deserialize(&mut d)
    .and_then(|meta| d.end().map(|()| meta));
    match (parsed, stop) {
        (_, Some(e)) => Err(e),
        (Ok(meta), None) => Ok(meta),
        (Err(e), None) => Err(refused(LabelProblem::Malformed {
            detail: e.to_string(),
        })),
    }
}

/// A writer that counts what goes through it.
struct Counted<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counted<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }
    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// The labels CSV and the cost file of one save, written label by label.
pub(super) struct Files<'a, W: Write> {
    person: &'a str,
    /// The labels CSV's writer until the first label gives the widths.
    csv_out: Option<W>,
    rows: Option<TransitionsWriter<W>>,
    costs: csv::Writer<W>,
    seconds: f64,
    queries: usize,
    cell: String,
}

impl<'a, W: Write> Files<'a, W> {
    pub(super) fn new(person: &'a str, csv_out: W, cost_out: W) -> std::io::Result<Self> {
        let mut costs = csv::Writer::from_writer(cost_out);
        costs.write_record(COST_COLUMNS)?;
        Ok(Self {
            person,
            csv_out: Some(csv_out),
            rows: None,
            costs,
            seconds: 0.0,
            queries: 0,
            cell: String::new(),
        })
    }

    /// Both writers, flushed.
    pub(super) fn finish(self) -> std::io::Result<(W, W)> {
        let csv = match (self.rows, self.csv_out) {
            (Some(rows), _) => rows.finish()?,
            (None, Some(out)) => out,
            (None, None) => return Err(std::io::Error::other("no labels CSV writer")),
        };
        let cost = self
            .costs
            .into_inner()
            .map_err(|e| std::io::Error::other(e.into_error()))?;
        Ok((csv, cost))
    }
}

fn name(field: &'static str, index: Option<usize>, value: &str, max: usize) -> Result<()> {
    check_name(value, max).map_err(|problem| {
        refused(LabelProblem::Name {
            field,
            index,
            problem,
        })
    })
}

pub(super) fn io_error(source: std::io::Error) -> Error {
    Error::Io {
        path: PathBuf::from("labels"),
        source,
    }
}

impl<W: Write> Labels for Files<'_, W> {
    fn label(&mut self, index: usize, l: Label<'_>) -> Result<()> {
        name("group", Some(index), &l.group, MAX_ID_LEN)?;
        name("traj", Some(index), &l.traj, MAX_ID_LEN)?;
        self.seconds += l.seconds;
        if !(l.seconds.is_finite() && l.seconds >= 0.0 && self.seconds.is_finite()) {
            return Err(refused(LabelProblem::Seconds { index }));
        }
        if let Some(out) = self.csv_out.take() {
            let dims = Dims {
                state: l.state.len(),
                input: l.input.len(),
                action: l.action.len(),
                next_state: l.next_state.len(),
            };
            let empty = [
                ("state", dims.state),
                ("input", dims.input),
                ("action", dims.action),
            ];
            if let Some((what, _)) = empty.iter().find(|w| w.1 == 0) {
                return Err(refused(LabelProblem::NoValues { what }));
            }
            self.rows = Some(TransitionsWriter::new(out, &ID_COLUMNS, dims).map_err(io_error)?);
        }
        let rows = self
            .rows
            .as_mut()
            .ok_or_else(|| io_error(std::io::Error::other("no labels CSV writer")))?;
        let ids = [self.person, &l.group, &l.traj];
        rows.push(&ids, l.t, &l.state, &l.input, &l.action, &l.next_state)
            .map_err(|e| match e {
                teleop_data::Error::DimensionMismatch {
                    what,
                    expected,
                    got,
                    ..
                } => refused(LabelProblem::Width {
                    index,
                    what,
                    expected,
                    got,
                }),
                teleop_data::Error::NonFinite { what, .. } => {
                    refused(LabelProblem::NonFinite { index, what })
                }
                teleop_data::Error::Write { source, .. } => io_error(source),
                other => Error::from(other),
            })?;
        self.cell.clear();
        // Display: the shortest form that reads back as the same number.
        let _ = write!(self.cell, "{}", l.seconds);
        let query = index.to_string();
        let t = l.t.to_string();
        let record = [self.person, &query, &l.group, &l.traj, &t, &self.cell];
        self.costs
            .write_record(record)
            .map_err(|e| io_error(e.into()))?;
        self.queries += 1;
        Ok(())
    }
}

/// A label save checked by the dry run: who, from where, and what its files will take.
pub(super) struct Checked {
    pub(super) person: String,
    pub(super) source: String,
    pub(super) queries: usize,
    pub(super) seconds: f64,
    /// Bytes of the labels CSV and of the cost file.
    pub(super) bytes: u64,
}

/// The first two passes: `person` and `source` (read wherever they sit, the labels
/// skipped), then every label checked and its files' bytes counted without writing them.
pub(super) fn check(body: &[u8]) -> Result<Checked> {
    let meta = pass::<Skip>(body, None)?;
    let person = meta.person.unwrap_or_default();
    let source = meta.source.unwrap_or_default();
    if !valid_person(&person) {
        return Err(refused(LabelProblem::Person));
    }
    name("person", None, &person, MAX_PERSON_LEN)?;
    // The source is optional (a page with no recording loaded sends none).
    if !source.is_empty() {
        name("source", None, &source, MAX_SOURCE_LEN)?;
    }
    let sink = || Counted {
        inner: std::io::sink(),
        bytes: 0,
    };
    let mut dry = Files::new(&person, sink(), sink()).map_err(io_error)?;
    pass(body, Some(&mut dry))?;
    if dry.queries == 0 {
        return Err(refused(LabelProblem::Empty));
    }
    let (queries, seconds) = (dry.queries, dry.seconds);
    let (csv, cost) = dry.finish().map_err(io_error)?;
    Ok(Checked {
        queries,
        seconds,
        bytes: csv.bytes + cost.bytes,
        person,
        source,
    })
}

/// `person`'s own rule, on top of [`check_name`]: it names files.
fn valid_person(p: &str) -> bool {
    (1..=MAX_PERSON_LEN).contains(&p.len())
        && p.bytes()
            .all(|b| b.is_ascii_alphanumeric() || b == b'-' || b == b'_')
}
