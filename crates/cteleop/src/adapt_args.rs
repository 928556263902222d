//! The adaptation flags `cteleop replay` and `cteleop ros2` share (issue 32):
//! whether the controller learns its user, how often, and the training
//! population each round replays a share of.

use std::path::PathBuf;
use std::sync::Arc;

use anyhow::{Context, Result, bail};
use clap::Args;
use teleop_model::TrainingData;
use teleop_session::AdaptSettings;

/// `--adapt` and its settings.
#[derive(Debug, Args)]
pub(crate) struct AdaptArgs {
    /// The controller learns its user: after every --adapt-every answers a
    /// copy is fine-tuned on them and takes over at a step boundary (off the
    /// control thread live; a replay waits for each round, so the same seed
    /// gives the same versions); a stored session keeps its versions.
    #[arg(long)]
    pub adapt: bool,
    /// Answers between adaptation rounds (1 to 10000).
    #[arg(long, default_value_t = 20, requires = "adapt", value_name = "N")]
    adapt_every: u64,
    /// Transitions CSV of the controller's training population, of which
    /// each round replays --adapt-replay-share (needed when it is above 0).
    #[arg(long, requires = "adapt", value_name = "FILE")]
    adapt_replay: Option<PathBuf>,
    /// Share of each round's rows replayed from --adapt-replay (0 to 0.9).
    #[arg(long, default_value_t = 0.5, requires = "adapt", value_name = "R")]
    adapt_replay_share: f64,
    /// Seed of the adaptation rounds.
    #[arg(long, default_value_t = 0, requires = "adapt", value_name = "N")]
    adapt_seed: u64,
}

/// What the flags ask for: the settings, and the replay population when one
/// was given.
pub(crate) struct Adapt {
    pub settings: AdaptSettings,
    population: Option<(PathBuf, teleop_data::Transitions)>,
}

impl Adapt {
    /// The population's rows for a controller of `dims` (its first columns,
    /// as a replay reads a recording).
    pub(crate) fn population(
        &self,
        dims: teleop_model::PredictorDims,
    ) -> Result<Option<Arc<TrainingData>>> {
        self.population
            .as_ref()
            .map(|(path, t)| {
                teleop_store::replay_rows_for(t, dims)
                    .map(Arc::new)
                    .with_context(|| format!("--adapt-replay {}", path.display()))
            })
            .transpose()
    }
}

impl AdaptArgs {
    /// The checked settings (`wait`: whether each round is waited for) and
    /// the population read from --adapt-replay; `None` without --adapt.
    pub(crate) fn read(&self, wait: bool) -> Result<Option<Adapt>> {
        if !self.adapt {
            return Ok(None);
        }
        let settings = AdaptSettings {
            every: self.adapt_every,
            replay_share: self.adapt_replay_share,
            seed: self.adapt_seed,
            wait,
            ..Default::default()
        };
        settings.check().context("--adapt")?;
        let population = match &self.adapt_replay {
            Some(path) => {
                let t = teleop_data::Transitions::read_csv(path)
                    .with_context(|| format!("--adapt-replay {}", path.display()))?;
                Some((path.clone(), t))
            }
            None if settings.replay_share > 0.0 => bail!(
                "--adapt: --adapt-replay-share is {} and no --adapt-replay population was given (or give --adapt-replay-share 0)",
                settings.replay_share
            ),
            None => None,
        };
        Ok(Some(Adapt {
            settings,
            population,
        }))
    }
}
