//! The server's settings, checked once into [`ValidServeConfig`].

use std::net::SocketAddr;
use std::path::PathBuf;
use std::time::Duration;

use crate::error::{Error, Result};
use teleop_store::{DEFAULT_MAX_WAL_BYTES, MIN_MAX_WAL_BYTES};
use teleop_store::{DEFAULT_SNAPSHOT_EVERY, DbUrl, Durability};

/// Environment variable read for the access token when no token is given.
pub const TOKEN_ENV: &str = "CTELEOP_TOKEN";

/// Default [`ServeConfig::labels_quota`]: 1 GiB, some 5 million labels of a 7-DoF arm.
pub const DEFAULT_LABELS_QUOTA: u64 = 1 << 30;

/// Shortest access token accepted, in bytes.
pub const MIN_TOKEN_LEN: usize = 16;

/// Unchecked server settings; [`ServeConfig::check`] validates them. Every
/// limit has a default that fits real controllers, recordings and a lab's
/// clients; each can be changed from the command line.
#[derive(Debug, Clone, PartialEq)]
pub struct ServeConfig {
    /// The training population adapting sessions replay a share of
    /// (`cteleop serve --adapt-replay`; default none): each controller
    /// replays its first state, input and action columns, as a replay reads
    /// a recording (a simulator's population with an extra state column fits
    /// its 7-state controller). Without it, or when it has fewer columns
    /// than the controller takes or a value no controller can train on
    /// (beyond f32), a session asking `adapt` with a `replay_share` above 0
    /// is refused (`replay_population`, the message naming the file and the
    /// first missing column or the row and column of the value).
    pub adapt_replay: Option<std::sync::Arc<teleop_data::Transitions>>,
    /// Address to bind (default `127.0.0.1:8787`; port 0 picks a free one).
    pub addr: SocketAddr,
    /// The store (default the SQLite file `cteleop.db`): a file, which one
    /// server at a time may hold ([`teleop_store::Error::DatabaseInUse`]), or
    /// a PostgreSQL database (feature `postgres`) that any number of servers
    /// share, each session owned by one of them at a time (`docs/fleet.md`).
    pub db: DbUrl,
    /// Allow a non-loopback address (default false; needs a token too).
    pub allow_remote: bool,
    /// Access token, checked on every `/v1` request when set (default none;
    /// required for a non-loopback address). At least 16 characters from
    /// `A-Z a-z 0-9 - . _ ~`.
    pub token: Option<String>,
    /// Host names (optionally `name:port`) that requests may name besides the
    /// bound address and, on loopback, `localhost`, `127.0.0.1` and `[::1]`:
    /// e.g. the name of a TLS proxy in front (default none).
    pub allowed_hosts: Vec<String>,
    /// Folders controllers may be opened from (default `out/models`, where
    /// `cteleop reproduce` writes them).
    pub models: Vec<PathBuf>,
    /// Folders transitions CSVs may be read from, for the web UI's label mode
    /// (default `out`).
    pub data: Vec<PathBuf>,
    /// Folder the label mode writes its CSVs and cost files to (default `labels`).
    pub labels: PathBuf,
    /// Bytes the files directly in the labels folder may take (default 1 GiB): a label
    /// save that would take them over it is refused (`labels_quota`) and writes nothing,
    /// so labels cannot fill the disk the database lives on.
    pub labels_quota: u64,
    /// Serve the web UI at `/` (default true).
    pub ui: bool,
    /// Commit durability (default [`Durability::Normal`]).
    pub durability: Durability,
    /// Largest controller file opened, bytes (default 64 MiB).
    pub max_model_bytes: u64,
    /// Largest transitions CSV read, bytes (default 256 MiB).
    pub max_data_bytes: u64,
    /// Most rows of a transitions CSV read (default 200 000), applied while parsing.
    pub max_data_rows: usize,
    /// Sessions kept in memory; the least recently used idle one is evicted
    /// beyond this (its state is in the database) (default 256).
    pub max_sessions: usize,
    /// Open connections (HTTP and WebSocket each; default 128). A connection
    /// beyond it is closed at once.
    pub max_connections: usize,
    /// Time a client has to send a request's headers (default 10 s).
    pub header_timeout: Duration,
    /// A WebSocket that sends nothing for this long is closed (default 60 s).
    pub idle_timeout: Duration,
    /// A connection whose writes make no progress for this long (a client that
    /// does not read its responses or messages) is closed, HTTP and WebSocket
    /// alike (default 10 s).
    pub send_timeout: Duration,
    /// Largest HTTP request body, bytes (default 64 KiB).
    pub max_body_bytes: usize,
    /// Largest WebSocket message, bytes (default 64 KiB).
    pub max_message_bytes: usize,
    /// Sustained WebSocket messages per second per connection (default 5000:
    /// a decide and a feedback per step at 1 kHz is 2000).
    pub max_messages_per_second: f64,
    /// Messages a connection may send in a burst above that rate (default 1000).
    pub message_burst: f64,
    /// Steps between calibrator snapshots, at least (default 1000; a large
    /// state waits longer, [`crate::SNAPSHOT_BYTES_PER_STEP`]).
    pub snapshot_every: u64,
    /// Cap on the WAL file, bytes (default 64 MiB, at least 1 MiB): when it
    /// passes half of this a checkpoint copies it into the database and
    /// empties it, commits waiting meanwhile. A reader holding a read
    /// transaction open can keep it above until it ends.
    pub max_wal_bytes: u64,
}

impl Default for ServeConfig {
    fn default() -> Self {
        Self {
            adapt_replay: None,
            addr: SocketAddr::from(([127, 0, 0, 1], 8787)),
            db: DbUrl::Sqlite(PathBuf::from("cteleop.db")),
            allow_remote: false,
            token: None,
            allowed_hosts: Vec::new(),
            models: vec![PathBuf::from("out/models")],
            data: vec![PathBuf::from("out")],
            labels: PathBuf::from("labels"),
            labels_quota: DEFAULT_LABELS_QUOTA,
            ui: true,
            durability: Durability::Normal,
            max_model_bytes: 64 << 20,
            max_data_bytes: 256 << 20,
            max_data_rows: 200_000,
            max_sessions: 256,
            max_connections: 128,
            header_timeout: Duration::from_secs(10),
            idle_timeout: Duration::from_secs(60),
            send_timeout: Duration::from_secs(10),
            max_body_bytes: 64 * 1024,
            max_message_bytes: 64 * 1024,
            max_messages_per_second: 5000.0,
            message_burst: 1000.0,
            snapshot_every: DEFAULT_SNAPSHOT_EVERY,
            max_wal_bytes: DEFAULT_MAX_WAL_BYTES,
        }
    }
}

/// Checked [`ServeConfig`].
#[derive(Debug, Clone, PartialEq)]
pub struct ValidServeConfig(ServeConfig);

impl ValidServeConfig {
    /// The settings.
    pub fn config(&self) -> &ServeConfig {
        &self.0
    }
}

fn invalid(reason: &'static str) -> Error {
    Error::InvalidConfig { reason }
}

/// Whether `host` is a plausible host name or `name:port` (letters, digits,
/// `-`, `.`, `:`, `[`, `]`).
fn valid_host(host: &str) -> bool {
    !host.is_empty()
        && host.len() <= 253
        && host
            .bytes()
            .all(|b| b.is_ascii_alphanumeric() || b"-.:[]".contains(&b))
}

impl ServeConfig {
    /// Checks the settings: a non-loopback address needs `allow_remote` and
    /// a token; limits must be positive.
    pub fn check(self) -> Result<ValidServeConfig> {
        if !self.addr.ip().is_loopback() {
            if !self.allow_remote {
                return Err(Error::RemoteNotAllowed { addr: self.addr });
            }
            if self.token.is_none() {
                return Err(Error::TokenRequired { addr: self.addr });
            }
        }
        if let Some(t) = &self.token {
            if t.len() < MIN_TOKEN_LEN {
                return Err(invalid("the access token must be at least 16 characters"));
            }
            if !t
                .bytes()
                .all(|b| b.is_ascii_alphanumeric() || b"-._~".contains(&b))
            {
                return Err(invalid("the access token may only use A-Z a-z 0-9 - . _ ~"));
            }
        }
        if !self.allowed_hosts.iter().all(|h| valid_host(h)) {
            return Err(invalid(
                "an allowed host must be a host name or name:port (letters, digits, - . : [ ])",
            ));
        }
        let sizes = [
            self.max_body_bytes,
            self.max_message_bytes,
            self.max_data_rows,
            self.max_sessions,
            self.max_connections,
        ];
        if sizes.contains(&0) || self.max_model_bytes == 0 || self.max_data_bytes == 0 {
            return Err(invalid("size and count limits must be positive"));
        }
        if self.labels_quota == 0 {
            return Err(invalid(
                "the labels quota must be a positive number of bytes",
            ));
        }
        if self.header_timeout.is_zero()
            || self.idle_timeout.is_zero()
            || self.send_timeout.is_zero()
        {
            return Err(invalid("timeouts must be positive"));
        }
        let rate_ok =
            self.max_messages_per_second.is_finite() && self.max_messages_per_second > 0.0;
        let burst_ok = self.message_burst.is_finite() && self.message_burst >= 1.0;
        if !(rate_ok && burst_ok) {
            return Err(invalid(
                "the message rate must be positive and the burst at least 1",
            ));
        }
        if self.snapshot_every == 0 {
            return Err(invalid("snapshot_every must be at least 1"));
        }
        if self.max_wal_bytes < MIN_MAX_WAL_BYTES {
            return Err(invalid("max_wal_bytes must be at least 1 MiB (1048576)"));
        }
        Ok(ValidServeConfig(self))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn non_loopback_needs_the_flag_and_a_token() {
        let remote = ServeConfig {
            addr: "0.0.0.0:0".parse().unwrap(),
            ..ServeConfig::default()
        };
        assert!(matches!(
            remote.clone().check(),
            Err(Error::RemoteNotAllowed { .. })
        ));
        let flagged = ServeConfig {
            allow_remote: true,
            ..remote.clone()
        };
        assert!(matches!(
            flagged.clone().check(),
            Err(Error::TokenRequired { .. })
        ));
        let short = ServeConfig {
            token: Some("short".into()),
            ..flagged.clone()
        };
        assert!(matches!(short.check(), Err(Error::InvalidConfig { .. })));
        let ok = ServeConfig {
            token: Some("0123456789abcdef-XYZ".into()),
            ..flagged
        };
        assert!(ok.check().is_ok());
        assert!(
            ServeConfig::default().check().is_ok(),
            "loopback needs no token"
        );
    }

    #[test]
    fn every_limit_is_checked() {
        let d = ServeConfig::default;
        for bad in [
            ServeConfig {
                max_sessions: 0,
                ..d()
            },
            ServeConfig {
                max_connections: 0,
                ..d()
            },
            ServeConfig {
                max_model_bytes: 0,
                ..d()
            },
            ServeConfig {
                max_data_rows: 0,
                ..d()
            },
            ServeConfig {
                header_timeout: Duration::ZERO,
                ..d()
            },
            ServeConfig {
                idle_timeout: Duration::ZERO,
                ..d()
            },
            ServeConfig {
                send_timeout: Duration::ZERO,
                ..d()
            },
            ServeConfig {
                max_messages_per_second: f64::NAN,
                ..d()
            },
            ServeConfig {
                message_burst: 0.5,
                ..d()
            },
            ServeConfig {
                snapshot_every: 0,
                ..d()
            },
            ServeConfig {
                max_wal_bytes: MIN_MAX_WAL_BYTES - 1,
                ..d()
            },
            ServeConfig {
                labels_quota: 0,
                ..d()
            },
            ServeConfig {
                allowed_hosts: vec!["evil host\r\n".into()],
                ..d()
            },
        ] {
            assert!(bad.clone().check().is_err(), "{bad:?}");
        }
    }
}
