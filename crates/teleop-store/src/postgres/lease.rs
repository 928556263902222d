//! One owner per session: the lease a store claims, renews and gives up
//! (the module docs of `crate::postgres` say why a lease row).

use super::{PgStore, on};
use crate::error::{Error, Result};

impl PgStore {
    /// Takes session `id` for this store: free, expired or already its own,
    /// it is leased for the TTL (a new epoch, so that a former owner's late
    /// commits are refused); another live owner's lease is
    /// [`Error::SessionElsewhere`], with how long it has left.
    pub fn claim(&mut self, id: i64) -> Result<()> {
        let pg = on(&self.target);
        let ttl = self.ttl_ms();
        let won = self
            .client
            .query_opt(
                "INSERT INTO leases (session, owner, epoch, expires_at) \
                 VALUES ($1, $2, 1, clock_timestamp() + make_interval(secs => $3::FLOAT8 / 1000)) \
                 ON CONFLICT (session) DO UPDATE SET owner = excluded.owner, \
                 epoch = leases.epoch + 1, expires_at = excluded.expires_at \
                 WHERE leases.owner = excluded.owner OR leases.expires_at <= clock_timestamp() \
                 RETURNING epoch",
                &[&id, &self.owner, &ttl],
            )
            .map_err(&pg)?;
        if let Some(row) = won {
            self.leases.insert(id, row.get(0));
            return Ok(());
        }
        let held = self
            .client
            .query_opt(
                "SELECT owner, GREATEST(0, EXTRACT(EPOCH FROM expires_at - clock_timestamp()) * 1000)::FLOAT8 \
                 FROM leases WHERE session = $1",
                &[&id],
            )
            .map_err(&pg)?;
        let (owner, left): (String, f64) =
            held.map_or((String::new(), 0.0), |r| (r.get(0), r.get(1)));
        Err(Error::SessionElsewhere {
            id,
            owner,
            retry_after_ms: left.ceil() as u64,
        })
    }

    /// Renews the lease of every session this store owns (call it more often
    /// than the TTL while a session is idle: a commit renews its own). Drops
    /// the ones it lost; returns how many it still holds.
    pub fn renew(&mut self) -> Result<usize> {
        let pg = on(&self.target);
        let ttl = self.ttl_ms();
        let kept: Vec<i64> = self
            .client
            .query(
                "UPDATE leases SET expires_at = clock_timestamp() + make_interval(secs => $2::FLOAT8 / 1000) \
                 WHERE owner = $1 AND expires_at > clock_timestamp() RETURNING session",
                &[&self.owner, &ttl],
            )
            .map_err(&pg)?
            .iter()
            .map(|r| r.get(0))
            .collect();
        self.leases.retain(|id, _| kept.contains(id));
        Ok(self.leases.len())
    }

    /// Gives session `id` up (another store may claim it at once).
    pub fn release(&mut self, id: i64) -> Result<()> {
        let pg = on(&self.target);
        if let Some(epoch) = self.leases.remove(&id) {
            self.client
                .execute(
                    "DELETE FROM leases WHERE session = $1 AND owner = $2 AND epoch = $3",
                    &[&id, &self.owner, &epoch],
                )
                .map_err(pg)?;
        }
        Ok(())
    }
}
