//! The sessions held in memory: at most `capacity`, the least recently used
//! idle one evicted beyond that. Every acknowledged step is in the database,
//! so an evicted session reopens bit-identically (a decision awaiting its
//! feedback is not kept: decide again).

use std::collections::HashMap;
use std::sync::{Arc, Mutex};

use crate::store::{ModelHandle, Session};

/// One live session.
pub(crate) struct Live {
    pub id: i64,
    pub user: String,
    pub model: ModelHandle,
    pub session: Session,
    /// Memory ran ahead of the database (a commit failed and the resume
    /// after it too): refuse until reopened.
    pub broken: bool,
}

struct Entry {
    live: Arc<Mutex<Live>>,
    used: u64,
}

/// The live sessions by id, with their last use.
pub(crate) struct LiveSessions {
    map: HashMap<i64, Entry>,
    clock: u64,
    capacity: usize,
}

impl LiveSessions {
    pub(crate) fn new(capacity: usize) -> Self {
        Self {
            map: HashMap::new(),
            clock: 0,
            capacity,
        }
    }

    pub(crate) fn len(&self) -> usize {
        self.map.len()
    }

    /// The session `id`, if in memory, marked as just used.
    pub(crate) fn get(&mut self, id: i64) -> Option<Arc<Mutex<Live>>> {
        self.clock += 1;
        let clock = self.clock;
        self.map.get_mut(&id).map(|e| {
            e.used = clock;
            e.live.clone()
        })
    }

    pub(crate) fn remove(&mut self, id: i64) {
        self.map.remove(&id);
    }

    /// Makes room for one more: evicts the least recently used session that
    /// nobody holds (no request or WebSocket is using it). `false` when every
    /// session is in use.
    pub(crate) fn make_room(&mut self) -> bool {
        if self.map.len() < self.capacity {
            return true;
        }
        let idle = self
            .map
            .iter()
            .filter(|(_, e)| Arc::strong_count(&e.live) == 1)
            .min_by_key(|(_, e)| e.used)
            .map(|(id, _)| *id);
        match idle {
            Some(id) => {
                self.map.remove(&id);
                true
            }
            None => false,
        }
    }

    /// Holds `live` (after [`LiveSessions::make_room`]).
    pub(crate) fn insert(&mut self, live: Live) -> Arc<Mutex<Live>> {
        self.clock += 1;
        let id = live.id;
        let live = Arc::new(Mutex::new(live));
        self.map.insert(
            id,
            Entry {
                live: live.clone(),
                used: self.clock,
            },
        );
        live
    }
}
