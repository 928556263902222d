#!/usr/bin/env python3
"""Importing a 1-million-frame LeRobot dataset: teleop-import beside pandas + pyarrow.

    bench/setup.sh        # bench/.venv with pandas and pyarrow
    cargo build --release -p teleop-import --features lerobot --example read_lerobot
    bench/.venv/bin/python bench/lerobot_bench.py [--frames N] [--reps N] [--write BENCHMARKS.md]

The dataset (codebase v3.0, written here with pyarrow in the layout and schema lerobot 0.7.1
writes: see tests/fixtures/recordings/lerobot_v3.0, whose meta/info.json it copies):
`--frames` frames in episodes of 500, `observation.state` float32 x 7,
`observation.input` float32 x 2, `action` float32 x 7, the index columns, snappy, one row
group per episode, files of at most 100 MB. Seeded: the same files every run.

Both sides read every data file into the same arrays: state (N, 7), input (N, 2) and
action (N, 7) as float64, and the episode ids. Ours is `read_lerobot` (the example prints
its own wall time, so process start is not counted). pandas: `pd.read_parquet` of the
needed columns, then `np.stack` of each list column (what the pandas route gives); pyarrow:
the tuned route (`flatten().to_numpy()` of each fixed-size list column, reshaped), shown
for reference. Each side runs `--reps` times, alternating which goes first; the table
gives medians and ratios of medians. With --write it replaces the "LeRobot import
(issue 19)" section of that file.
"""

import argparse
import json
import os
import shutil
import statistics
import subprocess
import time

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SECTION = "## LeRobot import (issue 19)"
FIXTURE = os.path.join(ROOT, "tests", "fixtures", "recordings", "lerobot_v3.0")
EXAMPLE = os.path.join(ROOT, "target", "release", "examples", "read_lerobot")
EPISODE = 500
FEATURES = [("observation.state", 7), ("observation.input", 2), ("action", 7)]


def make_dataset(root, frames, seed=0):
    """A v3.0 dataset of `frames` frames under `root` (rewritten each time)."""
    shutil.rmtree(root, ignore_errors=True)
    os.makedirs(os.path.join(root, "meta"))
    rng = np.random.default_rng(seed)
    info = json.load(open(os.path.join(FIXTURE, "meta", "info.json")))
    episodes = (frames + EPISODE - 1) // EPISODE
    info.update(total_episodes=episodes, total_frames=frames,
                splits={"train": f"0:{episodes}"})
    json.dump(info, open(os.path.join(root, "meta", "info.json"), "w"), indent=4)
    schema = pq.read_schema(os.path.join(FIXTURE, "data", "chunk-000", "file-000.parquet"))
    per_file = 100 * 2**20 // (4 * 16 + 8 * 4 + 4)  # about 100 MB of values per file
    done, ep, file_index = 0, 0, 0
    while done < frames:
        n_file = min(per_file, frames - done)
        path = os.path.join(root, "data", "chunk-000", f"file-{file_index:03d}.parquet")
        os.makedirs(os.path.dirname(path), exist_ok=True)
        with pq.ParquetWriter(path, schema, compression="snappy") as w:
            written = 0
            while written < n_file:
                n = min(EPISODE, n_file - written)
                cols = {}
                for name, width in FEATURES:
                    flat = rng.normal(size=n * width).astype(np.float32)
                    cols[name] = pa.FixedSizeListArray.from_arrays(pa.array(flat), width)
                frame = np.arange(n, dtype=np.int64)
                cols["timestamp"] = pa.array((frame / 10).astype(np.float32))
                cols["frame_index"] = pa.array(frame)
                cols["episode_index"] = pa.array(np.full(n, ep, dtype=np.int64))
                cols["index"] = pa.array(np.arange(done + written, done + written + n))
                cols["task_index"] = pa.array(np.zeros(n, dtype=np.int64))
                w.write_table(pa.table(cols, schema=schema), row_group_size=n)
                written += n
                ep += 1
        done += n_file
        file_index += 1


def data_files(root):
    out = []
    for d, _, files in os.walk(os.path.join(root, "data")):
        out += [os.path.join(d, f) for f in files if f.endswith(".parquet")]
    return sorted(out)


def with_pandas(root):
    start = time.perf_counter()
    cols = [name for name, _ in FEATURES] + ["episode_index", "frame_index"]
    df = pd.concat([pd.read_parquet(f, columns=cols) for f in data_files(root)],
                   ignore_index=True)
    arrays = {name: np.stack(df[name].to_numpy()).astype(np.float64) for name, _ in FEATURES}
    episodes = df["episode_index"].to_numpy()
    elapsed = time.perf_counter() - start
    return elapsed, len(episodes), arrays


def with_pyarrow(root):
    start = time.perf_counter()
    cols = [name for name, _ in FEATURES] + ["episode_index", "frame_index"]
    table = pa.concat_tables([pq.read_table(f, columns=cols) for f in data_files(root)])
    arrays = {}
    for name, width in FEATURES:
        flat = table.column(name).combine_chunks().flatten().to_numpy()
        arrays[name] = flat.reshape(-1, width).astype(np.float64)
    episodes = table.column("episode_index").to_numpy()
    elapsed = time.perf_counter() - start
    return elapsed, len(episodes), arrays


def with_ours(root):
    out = subprocess.run([EXAMPLE, root, "1"], check=True, capture_output=True, text=True)
    seconds, rows = out.stdout.split()
    return float(seconds), int(rows)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=1_000_000)
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--dir", default=os.path.join(ROOT, "target", "lerobot-bench"))
    p.add_argument("--write")
    args = p.parse_args()
    make_dataset(args.dir, args.frames)
    size = sum(os.path.getsize(f) for f in data_files(args.dir))
    ours, pandas_t, arrow_t = [], [], []
    for r in range(args.reps):
        sides = ["ours", "pandas", "pyarrow"]
        if r % 2:
            sides.reverse()
        for side in sides:
            if side == "ours":
                t, n = with_ours(args.dir)
                ours.append(t)
            elif side == "pandas":
                t, n, _ = with_pandas(args.dir)
                pandas_t.append(t)
            else:
                t, n, _ = with_pyarrow(args.dir)
                arrow_t.append(t)
            assert n == args.frames, (side, n)
    m = {k: statistics.median(v) for k, v in
         [("ours", ours), ("pandas", pandas_t), ("pyarrow", arrow_t)]}
    md = [SECTION, "",
          "Generated by `bench/.venv/bin/python bench/lerobot_bench.py --write BENCHMARKS.md` "
          f"({args.frames:,} frames in episodes of {EPISODE}, {size / 2**20:.0f} MB of "
          f"snappy parquet; pandas {pd.__version__}, pyarrow {pa.__version__}, numpy "
          f"{np.__version__}; {args.reps} repetitions alternating sides, medians; load "
          f"{' '.join(open('/proc/loadavg').read().split()[:3])} at the end). Every side "
          "reads state, input and action into float64 arrays and the episode ids.", "",
          "| reader | median | its time / ours |", "|---|---|---|",
          f"| teleop-import `read_lerobot` (into `Transitions`) | {m['ours'] * 1e3:.0f} ms | 1 |",
          f"| pandas `read_parquet` + `np.stack` | {m['pandas'] * 1e3:.0f} ms | "
          f"{m['pandas'] / m['ours']:.2f} |",
          f"| pyarrow `read_table` + `flatten().to_numpy()` (tuned) | {m['pyarrow'] * 1e3:.0f} ms"
          f" | {m['pyarrow'] / m['ours']:.2f} |"]
    text = "\n".join(md) + "\n"
    print(text)
    if args.write:
        import sys
        sys.path.insert(0, HERE)
        from report import replace_section
        replace_section(args.write, SECTION, text)


if __name__ == "__main__":
    main()
