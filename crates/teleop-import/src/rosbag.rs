//! ROS 2 bags (rosbag2), MCAP or SQLite storage: `sensor_msgs/msg/Joy` and
//! `sensor_msgs/msg/JointState` messages turned into control steps.
//!
//! How topics are aligned in time: the joint states split into episodes
//! where they fall silent for longer than `gap_s`. In an episode, control
//! ticks come every `1 / rate` seconds from the first moment both topics
//! have spoken (the later of its first JointState and its first Joy) to its
//! last JointState. At each tick the state is the positions of the nearest
//! JointState at or before it and the input the chosen axes of the nearest
//! Joy at or before it (the nearest earlier message of each topic). The
//! intended action of a tick is the state at the next tick minus this one,
//! wrapped to (-pi, pi] (the paper's `a = next - current`); the last tick,
//! after which no JointState arrived, has none and is dropped. Times are the
//! bag's receive times (rosbag2's `timestamp`, MCAP's `log_time`), which
//! must not decrease within a topic.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use teleop_data::{Transitions, TransitionsBuilder};
use teleop_rosmsg::{JointState, Joy};
use teleop_sim::wrap_angle;

use crate::error::{Error, Result};
use crate::mapping::BagMapping;

/// Bag files larger than this are refused.
const MAX_BAG_BYTES: u64 = 16 << 30;

const JOY_TYPE: &str = "sensor_msgs/msg/Joy";
const JOINT_STATE_TYPE: &str = "sensor_msgs/msg/JointState";

/// Which of the two topics a message is on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Which {
    Joy,
    JointState,
}

/// A raw message: the storage file it is in (an index into the bag's
/// files), its topic, receive time (ns) and CDR bytes.
struct Raw {
    file: usize,
    which: Which,
    time: u64,
    data: Vec<u8>,
}

/// The storage files of a bag: a folder's `.mcap` or `.db3` files (in name
/// order, for split bags), or one such file.
fn storage_files(path: &Path) -> Result<Vec<PathBuf>> {
    let meta = std::fs::metadata(path).map_err(|e| Error::io(path, e))?;
    let is_storage = |p: &Path| {
        matches!(
            p.extension().and_then(|e| e.to_str()),
            Some("mcap") | Some("db3")
        )
    };
    if meta.is_file() {
        if is_storage(path) {
            return Ok(vec![path.to_path_buf()]);
        }
        return Err(Error::UnknownFormat {
            path: path.to_path_buf(),
            reason: "a ROS 2 bag is a folder, or its .mcap or .db3 file".into(),
        });
    }
    let mut files: Vec<PathBuf> = std::fs::read_dir(path)
        .map_err(|e| Error::io(path, e))?
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| is_storage(p) && p.is_file())
        .collect();
    files.sort();
    if files.is_empty() {
        return Err(Error::UnknownFormat {
            path: path.to_path_buf(),
            reason: "no .mcap or .db3 file in this folder".into(),
        });
    }
    Ok(files)
}

fn which(mapping: &BagMapping, topic: &str) -> Option<Which> {
    if topic == mapping.joy_topic {
        Some(Which::Joy)
    } else if topic == mapping.joint_states_topic {
        Some(Which::JointState)
    } else {
        None
    }
}

/// Checks a topic's type when it is one of ours.
fn check_type(file: &Path, topic: &str, w: Which, ty: &str) -> Result<()> {
    let want = match w {
        Which::Joy => JOY_TYPE,
        Which::JointState => JOINT_STATE_TYPE,
    };
    if ty == want {
        Ok(())
    } else {
        Err(Error::Bad {
            path: file.to_path_buf(),
            kind: "topic",
            name: topic.to_owned(),
            reason: format!("type {ty}, expected {want}"),
        })
    }
}

/// The messages of the two topics in an SQLite (`.db3`) storage file, and
/// every topic name the file has.
fn read_sqlite(
    file: &Path,
    index: usize,
    mapping: &BagMapping,
    out: &mut Vec<Raw>,
) -> Result<Vec<String>> {
    let corrupt = |e: rusqlite::Error| Error::Corrupt {
        path: file.to_path_buf(),
        format: "rosbag2 SQLite storage",
        source: e.into(),
    };
    let conn = rusqlite::Connection::open_with_flags(
        file,
        rusqlite::OpenFlags::SQLITE_OPEN_READ_ONLY | rusqlite::OpenFlags::SQLITE_OPEN_NO_MUTEX,
    )
    .map_err(corrupt)?;
    let mut topics = conn
        .prepare("SELECT id, name, type FROM topics")
        .map_err(corrupt)?;
    let list: Vec<(i64, String, String)> = topics
        .query_map([], |r| Ok((r.get(0)?, r.get(1)?, r.get(2)?)))
        .map_err(corrupt)?
        .collect::<rusqlite::Result<_>>()
        .map_err(corrupt)?;
    let mut ids = Vec::new();
    for (id, name, ty) in &list {
        if let Some(w) = which(mapping, name) {
            check_type(file, name, w, ty)?;
            ids.push((*id, w));
        }
    }
    let mut stmt = conn
        .prepare("SELECT topic_id, timestamp, data FROM messages ORDER BY id")
        .map_err(corrupt)?;
    let mut rows = stmt.query([]).map_err(corrupt)?;
    while let Some(row) = rows.next().map_err(corrupt)? {
        let topic: i64 = row.get(0).map_err(corrupt)?;
        let Some(&(_, w)) = ids.iter().find(|(id, _)| *id == topic) else {
            continue;
        };
        let time: i64 = row.get(1).map_err(corrupt)?;
        out.push(Raw {
            file: index,
            which: w,
            time: u64::try_from(time).unwrap_or(0),
            data: row.get(2).map_err(corrupt)?,
        });
    }
    Ok(list.into_iter().map(|(_, n, _)| n).collect())
}

/// The messages of the two topics in an MCAP storage file, and every topic
/// name the file has.
fn read_mcap(
    file: &Path,
    index: usize,
    mapping: &BagMapping,
    out: &mut Vec<Raw>,
) -> Result<Vec<String>> {
    let bytes = std::fs::read(file).map_err(|e| Error::io(file, e))?;
    let corrupt = |e: mcap::McapError| Error::Corrupt {
        path: file.to_path_buf(),
        format: "MCAP",
        source: e.into(),
    };
    let mut topics: Vec<String> = Vec::new();
    for m in mcap::MessageStream::new(&bytes).map_err(corrupt)? {
        let m = m.map_err(corrupt)?;
        let topic = &m.channel.topic;
        if !topics.contains(topic) {
            topics.push(topic.clone());
        }
        let Some(w) = which(mapping, topic) else {
            continue;
        };
        let ty = m.channel.schema.as_ref().map_or("", |s| s.name.as_str());
        check_type(file, topic, w, ty)?;
        if m.channel.message_encoding != "cdr" {
            return Err(Error::Bad {
                path: file.to_path_buf(),
                kind: "topic",
                name: topic.clone(),
                reason: format!(
                    "message encoding {:?}, expected cdr",
                    m.channel.message_encoding
                ),
            });
        }
        out.push(Raw {
            file: index,
            which: w,
            time: m.log_time,
            data: m.data.into_owned(),
        });
    }
    Ok(topics)
}

/// A CDR-encoded message (rosbag2's serialization): a 4-byte encapsulation
/// header (plain CDR, little or big endian), then the fields.
fn decode<T: DeserializeOwned>(file: &Path, topic: &str, k: usize, data: &[u8]) -> Result<T> {
    let bad = |reason: String| Error::Bad {
        path: file.to_path_buf(),
        kind: "message",
        name: topic.to_owned(),
        reason: format!("message {k}: {reason}"),
    };
    let (head, body) = data
        .split_at_checked(4)
        .ok_or_else(|| bad(format!("{} bytes, shorter than the CDR header", data.len())))?;
    let result = match (head[0], head[1]) {
        (0, 1) => cdr_encoding::from_bytes::<T, byteorder::LittleEndian>(body),
        (0, 0) => cdr_encoding::from_bytes::<T, byteorder::BigEndian>(body),
        (a, b) => return Err(bad(format!("encapsulation {a:02x}{b:02x}: not plain CDR"))),
    };
    result
        .map(|(m, _)| m)
        .map_err(|e| bad(format!("not a {}: {e}", std::any::type_name::<T>())))
}

/// Reads a bag into transitions (ids: `episode`; `t`: the tick in its episode).
pub fn read_bag(path: &Path, mapping: &BagMapping) -> Result<Transitions> {
    if !(mapping.rate_hz.is_finite() && (0.1..=10_000.0).contains(&mapping.rate_hz)) {
        return Err(Error::InvalidOption {
            name: "--bag-rate",
            value: mapping.rate_hz.to_string(),
            reason: "between 0.1 and 10000 Hz".into(),
        });
    }
    let mut raw = Vec::new();
    let mut topics = Vec::new();
    let files = storage_files(path)?;
    for (index, file) in files.iter().enumerate() {
        let meta = std::fs::metadata(file).map_err(|e| Error::io(file, e))?;
        if meta.len() > MAX_BAG_BYTES {
            return Err(Error::UnknownFormat {
                path: file.clone(),
                reason: format!(
                    "{} bytes: larger than the {MAX_BAG_BYTES}-byte cap",
                    meta.len()
                ),
            });
        }
        let names = match file.extension().and_then(|e| e.to_str()) {
            Some("mcap") => read_mcap(file, index, mapping, &mut raw)?,
            _ => read_sqlite(file, index, mapping, &mut raw)?,
        };
        topics.extend(names);
    }
    for (w, topic) in [
        (Which::Joy, &mapping.joy_topic),
        (Which::JointState, &mapping.joint_states_topic),
    ] {
        if !raw.iter().any(|r| r.which == w) {
            return Err(Error::Missing {
                path: path.to_path_buf(),
                kind: "topic",
                name: topic.clone(),
                available: if topics.is_empty() {
                    "no topics".into()
                } else {
                    topics.join(", ")
                },
            });
        }
    }
    let mut joys: Vec<(u64, Vec<f64>)> = Vec::new();
    let mut states: Vec<(u64, Vec<f64>)> = Vec::new();
    let mut joints = mapping.joints.clone();
    for r in &raw {
        let file = &files[r.file];
        match r.which {
            Which::Joy => {
                let topic = &mapping.joy_topic;
                let k = joys.len();
                let m: Joy = decode(file, topic, k, &r.data)?;
                let mut u = Vec::with_capacity(mapping.axes.len());
                for &a in &mapping.axes {
                    let v = m.axes.get(a).copied().ok_or_else(|| Error::Bad {
                        path: file.clone(),
                        kind: "message",
                        name: topic.clone(),
                        reason: format!("message {k}: {} axes, axis {a} is mapped", m.axes.len()),
                    })?;
                    u.push(f64::from(v));
                }
                monotonic(file, topic, &joys, r.time)?;
                joys.push((r.time, u));
            }
            Which::JointState => {
                let topic = &mapping.joint_states_topic;
                let k = states.len();
                let m: JointState = decode(file, topic, k, &r.data)?;
                let names = joints.get_or_insert_with(|| m.name.clone());
                if m.name.len() != m.position.len() {
                    return Err(Error::Bad {
                        path: file.clone(),
                        kind: "message",
                        name: topic.clone(),
                        reason: format!(
                            "message {k}: {} names, {} positions",
                            m.name.len(),
                            m.position.len()
                        ),
                    });
                }
                let mut q = Vec::with_capacity(names.len());
                for j in names.iter() {
                    let i = m
                        .name
                        .iter()
                        .position(|n| n == j)
                        .ok_or_else(|| Error::Missing {
                            path: file.clone(),
                            kind: "joint",
                            name: j.clone(),
                            available: format!(
                                "message {k} of {topic} names {}",
                                m.name.join(", ")
                            ),
                        })?;
                    q.push(m.position[i]);
                }
                monotonic(file, topic, &states, r.time)?;
                states.push((r.time, q));
            }
        }
    }
    if !(mapping.gap_s.is_finite() && mapping.gap_s > 0.0) {
        return Err(Error::InvalidOption {
            name: "--bag-gap",
            value: mapping.gap_s.to_string(),
            reason: "a positive number of seconds".into(),
        });
    }
    let period = ((1e9 / mapping.rate_hz).round() as u64).max(1);
    let gap = (mapping.gap_s * 1e9).round() as u64;
    align(&joys, &states, period, gap)
}

fn monotonic(file: &Path, topic: &str, seen: &[(u64, Vec<f64>)], time: u64) -> Result<()> {
    match seen.last() {
        Some((before, _)) if time < *before => Err(Error::Bad {
            path: file.to_path_buf(),
            kind: "topic",
            name: topic.to_owned(),
            reason: format!(
                "message {} at {time} ns is earlier than the one before it ({before} ns): timestamps must not decrease",
                seen.len()
            ),
        }),
        _ => Ok(()),
    }
}

/// The latest of `msgs` at or before `t` among `msgs[from..]`, if any.
fn at_or_before(msgs: &[(u64, Vec<f64>)], from: usize, t: u64) -> Option<usize> {
    let n = msgs[from..].partition_point(|m| m.0 <= t);
    (n > 0).then(|| from + n - 1)
}

/// The control steps of time-stamped joystick inputs and joint positions
/// (see the module's documentation): ticks `period` ns apart, episodes split
/// at silences of the joint states longer than `gap` ns.
pub(crate) fn align(
    joys: &[(u64, Vec<f64>)],
    states: &[(u64, Vec<f64>)],
    period: u64,
    gap: u64,
) -> Result<Transitions> {
    let s = states.first().map_or(0, |q| q.1.len());
    let l = joys.first().map_or(0, |u| u.1.len());
    let mut b = TransitionsBuilder::new(&["episode"], s, l, s, 0);
    let mut episode = 0u64;
    let mut start = 0;
    while start < states.len() {
        // This episode's joint states: states[start..end].
        let mut end = start + 1;
        while end < states.len() && states[end].0 - states[end - 1].0 <= gap {
            end += 1;
        }
        let (first, last) = (states[start].0, states[end - 1].0);
        let joy_from = joys.partition_point(|j| j.0 < first);
        let mut t = 0u64;
        if let Some(&(first_joy, _)) = joys.get(joy_from)
            && first_joy <= last
        {
            let mut tau = first.max(first_joy);
            while tau <= last {
                let (Some(si), Some(ji)) = (
                    at_or_before(&states[..end], start, tau),
                    at_or_before(joys, joy_from, tau),
                ) else {
                    break;
                };
                let next_tau = tau + period;
                let Some(ni) = at_or_before(&states[..end], start, next_tau) else {
                    break;
                };
                if ni == si && next_tau > last {
                    // No JointState after this tick: the recording ended.
                    break;
                }
                let (q, next) = (&states[si].1, &states[ni].1);
                let a: Vec<f64> = next.iter().zip(q).map(|(n, c)| wrap_angle(n - c)).collect();
                b.push(&[&episode.to_string()], t, q, &joys[ji].1, &a, &[])?;
                t += 1;
                tau = next_tau;
            }
        }
        if t > 0 {
            episode += 1;
        }
        start = end;
    }
    Ok(b.build())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn msgs(times: &[u64], v: impl Fn(usize) -> Vec<f64>) -> Vec<(u64, Vec<f64>)> {
        times.iter().enumerate().map(|(i, t)| (*t, v(i))).collect()
    }

    #[test]
    fn each_tick_takes_the_nearest_earlier_message_of_each_topic() {
        // States every 100 ms; the stick 20 ms after each; a 2 s silence, then more.
        let st: Vec<u64> = (0..5)
            .map(|k| k * 100)
            .chain((0..3).map(|k| 2500 + k * 100))
            .collect();
        let jt: Vec<u64> = st
            .iter()
            .take(4)
            .chain(st[5..7].iter())
            .map(|t| t + 20)
            .collect();
        let states = msgs(&st, |i| vec![i as f64]);
        let joys = msgs(&jt, |i| vec![10.0 * i as f64]);
        let t = align(&joys, &states, 100, 1000).unwrap_or_else(|e| panic!("{e}"));
        // Episode 0: ticks at 20, 120, 220, 320 (a state follows each); episode 1:
        // ticks at 2520, 2620 (the state at 2700 follows the second).
        assert_eq!(t.len(), 6);
        let rows: Vec<(String, u64, f64, f64, f64)> = (0..t.len())
            .map(|i| {
                (
                    t.ids(i)[0].clone(),
                    t.t(i),
                    t.state(i)[0],
                    t.input(i)[0],
                    t.action(i)[0],
                )
            })
            .collect();
        assert_eq!(
            rows,
            [
                ("0".into(), 0, 0.0, 0.0, 1.0),
                ("0".into(), 1, 1.0, 10.0, 1.0),
                ("0".into(), 2, 2.0, 20.0, 1.0),
                ("0".into(), 3, 3.0, 30.0, 1.0),
                ("1".into(), 0, 5.0, 40.0, 1.0),
                ("1".into(), 1, 6.0, 50.0, 1.0),
            ]
        );
        // Faster ticks than messages: the nearest earlier message repeats.
        let t = align(&joys, &states, 50, 1000).unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(t.state(1), [0.0]);
        assert_eq!(
            t.action(1),
            [1.0],
            "the state at the next tick (120) is the one at 100"
        );
    }
}
