//! Times reading a LeRobot dataset into transitions (state, input, action as
//! f64 arrays, episode ids): `cargo run --release -p teleop-import --features
//! lerobot --example read_lerobot -- DATASET [REPEATS]`. Prints one line per
//! repeat: `seconds rows`. `bench/lerobot_bench.py` runs it beside pandas.

use std::path::PathBuf;
use std::time::Instant;

use teleop_import::{LeRobotMapping, read_lerobot};

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let mut args = std::env::args().skip(1);
    let dir = PathBuf::from(args.next().ok_or("usage: read_lerobot DATASET [REPEATS]")?);
    let repeats: usize = args.next().map_or(Ok(1), |r| r.parse())?;
    for _ in 0..repeats {
        let start = Instant::now();
        let mut notices = Vec::new();
        let t = read_lerobot(&dir, &LeRobotMapping::default(), &mut notices)?;
        println!("{:.6} {}", start.elapsed().as_secs_f64(), t.len());
    }
    Ok(())
}
