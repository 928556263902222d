//! A server's folders, database and controller in a temporary directory, and the server
//! started on them.

use std::ffi::OsStr;
use std::path::PathBuf;

use teleop_model::{ControllerConfig, QuantileController};

use crate::support::{Spawned, spawn_serve};

/// The binary under test.
pub const EXE: &str = env!("CARGO_BIN_EXE_cteleop");

/// A server's folders and database in a temporary directory, with a 7-DoF
/// controller in its model folder.
pub struct Lab {
    dir: tempfile::TempDir,
}

impl Lab {
    pub fn new() -> Self {
        let dir = tempfile::tempdir().unwrap();
        for d in ["models", "data", "labels"] {
            std::fs::create_dir(dir.path().join(d)).unwrap();
        }
        QuantileController::init(ControllerConfig::PAPER_7DOF, 11)
            .unwrap()
            .save(dir.path().join("models/arm.safetensors"))
            .unwrap();
        Self { dir }
    }

    pub fn path(&self, rel: &str) -> PathBuf {
        self.dir.path().join(rel)
    }

    pub fn model(&self) -> PathBuf {
        self.path("models/arm.safetensors")
    }

    pub fn args(&self) -> Vec<std::ffi::OsString> {
        let mut v: Vec<std::ffi::OsString> = Vec::new();
        for (flag, rel) in [
            ("--db", "live.db"),
            ("--models", "models"),
            ("--data", "data"),
            ("--labels", "labels"),
        ] {
            v.push(flag.into());
            v.push(self.path(rel).into());
        }
        v
    }

    pub fn serve(&self, extra: &[&str]) -> Spawned {
        self.try_serve(extra).unwrap()
    }

    pub fn try_serve(&self, extra: &[&str]) -> Result<Spawned, String> {
        let mut args = self.args();
        args.extend(extra.iter().map(|a| a.into()));
        let refs: Vec<&OsStr> = args.iter().map(|a| a.as_os_str()).collect();
        spawn_serve(EXE, &refs)
    }
}
