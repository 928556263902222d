#!/usr/bin/env bash
# Runs the Rust benchmarks and the Python reference of the published pipeline side by side
# and writes BENCHMARKS.md and BENCHMARKS.json at the repository root.
#
#   bench/setup.sh          # once: bench/.venv with numpy and torch
#   bench/compare.sh        # ~5 minutes on 2 cores; ROUNDS=N (default 3), REPS=N (default 5)
#   bench/compare.sh onnx   # only the ONNX section (needs onnxruntime: bench/setup.sh)
#
# Each round runs `teleop-bench` (Rust) and `bench/reference.py` (Python) one after the
# other, alternating which goes first, so every ratio compares numbers measured minutes
# apart on the same machine. The Python end-to-end replay (minutes) and the Rust memory
# run (its own process, so its peak RSS is its own) run once. Raw outputs stay in
# target/bench-compare/. Not run by CI.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
rounds="${ROUNDS:-3}"
reps="${REPS:-5}"
py="$root/bench/.venv/bin/python"
out="$root/target/bench-compare"
if [ ! -x "$py" ]; then
    echo "bench/.venv is missing: run bench/setup.sh first" >&2
    exit 1
fi

load() { cut -d' ' -f1-3 /proc/loadavg; }
machine() {
    local cpu
    cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//' || echo unknown)"
    "$py" - "$out/machine.json" "$cpu" "$(nproc)" "$load_start" "$(load)" \
        "$(rustc --version)" "$(git rev-parse --short HEAD 2>/dev/null || echo unknown)" <<'PY'
import json, sys
path, cpu, cores, ls, le, rustc, commit = sys.argv[1:]
json.dump({"cpu": cpu, "cores": int(cores), "load_start": ls, "load_end": le,
           "rustc": rustc, "commit": commit}, open(path, "w"), indent=1)
PY
}

cargo build --release -p teleop-bench --bin teleop-bench --features onnx
bin="$root/target/release/teleop-bench"
rm -rf "$out"
mkdir -p "$out"
load_start="$(load)"

# `bench/compare.sh onnx`: only the ONNX section (fast path and tract beside onnxruntime).
if [ "${1:-}" = onnx ]; then
    for r in $(seq 1 "$rounds"); do
        if [ $((r % 2)) -eq 1 ]; then order="rust python"; else order="python rust"; fi
        for side in $order; do
            echo "round $r/$rounds: onnx, $side" >&2
            if [ "$side" = rust ]; then
                "$bin" onnx --reps "$reps" > "$out/rust_onnx_$r.json"
            else
                "$py" "$root/bench/reference.py" onnx --reps "$reps" > "$out/python_onnx_$r.json"
            fi
        done
    done
    machine
    python3 "$root/bench/report_onnx.py" "$out" "$root/BENCHMARKS.md"
    exit 0
fi

for r in $(seq 1 "$rounds"); do
    if [ $((r % 2)) -eq 1 ]; then order="rust python"; else order="python rust"; fi
    for side in $order; do
        echo "round $r/$rounds: $side" >&2
        if [ "$side" = rust ]; then
            "$bin" all --reps "$reps" > "$out/rust_$r.json"
        else
            "$py" "$root/bench/reference.py" calib forward decision train --reps "$reps" \
                > "$out/python_$r.json"
        fi
    done
done

echo "python: replay of every published run (once)" >&2
"$py" "$root/bench/reference.py" replay --reps 1 > "$out/python_replay.json"
echo "rust: memory, window 1e6 over 1e7 steps" >&2
"$bin" memory > "$out/rust_memory.json"
echo "rust: allocation test" >&2
cargo test --release -p teleop-bench --test alloc > "$out/alloc_test.txt" 2>&1 || true

machine

python3 "$root/bench/report.py" "$out" "$root/BENCHMARKS.md" "$root/BENCHMARKS.json"
