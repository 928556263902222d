//! What a session's decisions come from: a controller file the server
//! opened from its model folders, or the client's own predictions
//! (`"predictor": "client"`).

use std::path::{Path, PathBuf};
use std::sync::Arc;

use teleop_model::{
    AnyPredictor, ClientPredictor, Predictor, PredictorDims, Sidecar, TrainingData,
};
use teleop_session::ValidSessionSettings;

use crate::error::{Error, Result};
use crate::file_problem::FileProblem;
use crate::files::Folders;

/// The controller files a server opens: safetensors and PyTorch checkpoints
/// (the paper's network, or your own chain MLP with its `<name>.json`
/// sidecar), and ONNX graphs in a build with the `onnx` feature.
pub use teleop_model::CONTROLLER_EXTENSIONS;

/// A session's predictor with its identity: a controller loaded from a file,
/// with a hash of the file's bytes so a session can tell when its weights
/// changed; or a client predictor, named `client:SxLxA` by its widths.
#[derive(Debug, Clone)]
pub struct ModelHandle {
    path: PathBuf,
    hash: u64,
    predictor: Arc<AnyPredictor>,
    /// The training population an adapting session replays a share of.
    replay: Option<Arc<TrainingData>>,
}

/// The prefix of a client predictor's name.
const CLIENT_PREFIX: &str = "client:";

/// FNV-1a, 64 bits.
fn fnv1a(bytes: &[u8]) -> u64 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for b in bytes {
        h ^= u64::from(*b);
        h = h.wrapping_mul(0x0100_0000_01b3);
    }
    h
}

impl ModelHandle {
    /// Opens the controller `given` names inside `folders` (a regular file of
    /// at most `limit` bytes, read once: the hash and the weights come from
    /// the same bytes). Errors name `given`, not where it resolved to.
    pub fn open(folders: &Folders, given: &str, limit: u64) -> Result<Self> {
        let (path, bytes) = folders.read(given, limit)?;
        if !CONTROLLER_EXTENSIONS
            .iter()
            .any(|x| path.extension().is_some_and(|e| e == *x))
        {
            return Err(folders.refuse(
                given,
                FileProblem::WrongExtension {
                    expected: teleop_model::CONTROLLER_EXTENSIONS_TEXT,
                },
            ));
        }
        // A chain MLP's sidecar sits beside its weights, inside the folders
        // too; it is part of the model, so it is part of the hash.
        let mut hash = fnv1a(&bytes);
        let sidecar_path = Sidecar::path_for(&path);
        let sidecar = if !teleop_model::is_onnx(&path) && sidecar_path.is_file() {
            // Errors name the sidecar of what the client gave, not where it resolved.
            let shown = Path::new(given).with_extension("json");
            let shown = shown.to_string_lossy();
            let (_, text) = folders
                .read(&sidecar_path.to_string_lossy(), limit)
                .map_err(|e| match e {
                    Error::File { problem, .. } => folders.refuse(&shown, problem),
                    other => other,
                })?;
            hash = hash.rotate_left(1) ^ fnv1a(&text);
            let text = String::from_utf8(text)
                .map_err(|_| folders.refuse(&shown, FileProblem::Malformed))?;
            Some(
                Sidecar::parse(&text, &sidecar_path)
                    .map_err(|_| folders.refuse(&shown, FileProblem::Malformed))?,
            )
        } else {
            None
        };
        // The extension of the resolved file says how to parse the bytes.
        let net = AnyPredictor::from_bytes(&bytes, &path, sidecar.as_ref())
            .map_err(|_| folders.refuse(given, FileProblem::Malformed))?;
        Ok(Self {
            hash,
            predictor: Arc::new(net),
            path,
            replay: None,
        })
    }

    /// The predictor of a session whose controller runs in the client, of
    /// these widths (see [`ClientPredictor::new`]).
    pub fn client(dims: PredictorDims) -> Result<Self> {
        let predictor = ClientPredictor::new(dims).map_err(|_| Error::InvalidRequest {
            reason: "action_dim must be 1 to 4096, state_dim and input_dim at most 4096",
        })?;
        Ok(Self {
            path: PathBuf::from(format!(
                "{CLIENT_PREFIX}{}x{}x{}",
                dims.state, dims.input, dims.action
            )),
            hash: 0,
            predictor: Arc::new(AnyPredictor::Client(predictor)),
            replay: None,
        })
    }

    /// The predictor a stored session names: `client:SxLxA`, or a controller
    /// file opened through `folders`.
    pub fn reopen(folders: &Folders, stored: &str, limit: u64) -> Result<Self> {
        let dims = stored.strip_prefix(CLIENT_PREFIX).and_then(|d| {
            let v: Vec<usize> = d
                .split('x')
                .map(str::parse)
                .collect::<std::result::Result<_, _>>()
                .ok()?;
            match v[..] {
                [state, input, action] => Some(PredictorDims {
                    state,
                    input,
                    action,
                }),
                _ => None,
            }
        });
        match dims {
            Some(d) => Self::client(d),
            None => Self::open(folders, stored, limit),
        }
    }

    /// Loads the controller at `path` from anywhere (for tools and tests;
    /// the server opens controllers only through its folders).
    pub fn load(path: &Path) -> Result<Self> {
        let real = std::fs::canonicalize(path).map_err(|source| Error::Io {
            path: path.to_path_buf(),
            source,
        })?;
        let folder = real.parent().unwrap_or(Path::new("/")).to_path_buf();
        Self::open(
            &Folders::new("model", &[folder]),
            &real.to_string_lossy(),
            u64::MAX,
        )
    }

    /// The canonical path (`client:SxLxA` for a client predictor).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// FNV-1a hash of the file (0 for a client predictor).
    pub fn hash(&self) -> u64 {
        self.hash
    }

    /// The predictor, shared by every session on the same file.
    pub fn predictor(&self) -> &Arc<AnyPredictor> {
        &self.predictor
    }

    /// The same controller with the training population its adapting
    /// sessions replay a share of (rows of `state ++ input` and the action,
    /// the controller's widths; `teleop_session::AdaptSettings::replay_share`).
    /// Not part of the controller's identity: a session's weights are its
    /// own versions, stored with it.
    pub fn with_replay_population(mut self, rows: Arc<TrainingData>) -> Result<Self> {
        let dims = self.predictor.dims();
        if rows.in_dim() != dims.input_width() || rows.out_dim() != dims.action {
            return Err(teleop_session::Error::ReplayPopulation {
                reason: format!(
                    "rows of {} inputs and {} actions; the controller {} takes {} and gives {}",
                    rows.in_dim(),
                    rows.out_dim(),
                    self.path.display(),
                    dims.input_width(),
                    dims.action
                ),
            }
            .into());
        }
        self.replay = Some(rows);
        Ok(self)
    }

    /// The training population adapting sessions replay, if one was given.
    pub fn replay_population(&self) -> Option<&Arc<TrainingData>> {
        self.replay.as_ref()
    }

    /// A new session on this controller with `settings`, given the replay
    /// population when it adapts.
    pub fn new_session(&self, settings: ValidSessionSettings) -> Result<Session> {
        let mut session = Session::new(self.predictor.clone(), settings)?;
        self.give_replay_population(&mut session)?;
        Ok(session)
    }

    /// Gives an adapting `session` this controller's replay population, if
    /// there is one.
    pub(crate) fn give_replay_population(&self, session: &mut Session) -> Result<()> {
        if let (Some(rows), Some(_)) = (&self.replay, session.adaptation()) {
            session.set_replay_population(Arc::clone(rows))?;
        }
        Ok(())
    }

    /// Whether the client computes the predictions (no controller file).
    pub fn is_client(&self) -> bool {
        matches!(*self.predictor, AnyPredictor::Client(_))
    }
}

/// The rows of a transitions table as a replay population for adapting
/// sessions of a controller of `dims` ([`ModelHandle::with_replay_population`]):
/// `state ++ input` and the intended action of every row, the first
/// `dims.state` state, `dims.input` input and `dims.action` action columns,
/// as a replay reads a recording with more columns than its controller takes
/// (a simulator's extra state columns, say). Fewer columns than the
/// controller takes is a [`teleop_session::Error::ReplayPopulation`] naming
/// the file and the first column missing.
pub fn replay_rows_for(
    t: &teleop_data::Transitions,
    dims: teleop_model::PredictorDims,
) -> Result<TrainingData> {
    let refuse = |reason: String| {
        Error::from(teleop_session::Error::ReplayPopulation {
            reason: format!("{}: {reason}", t.source().display()),
        })
    };
    // The data error names the file and the first column missing.
    let (x, y) = t
        .rows_for(dims.state, dims.input, dims.action)
        .map_err(|e| {
            Error::from(teleop_session::Error::ReplayPopulation {
                reason: format!("{e} (the controller takes more columns than the file has)"),
            })
        })?;
    TrainingData::from_f64(&x, &y, dims.state + dims.input, dims.action)
        .map_err(|e| refuse(e.to_string()))
}

/// A live session of the server: the quantile controller shared by every
/// session on the same file, or the client's own predictions.
pub type Session = teleop_session::Session<Arc<AnyPredictor>>;
