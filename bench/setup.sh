#!/usr/bin/env bash
# Creates bench/.venv and installs the Python reference's dependencies (numpy, torch,
# onnx, onnxruntime, onnxscript for the ONNX side, pandas and pyarrow for the LeRobot import)
# from PyPI.
# Not run by CI. Usage: bench/setup.sh            (plain `pip install torch`)
#                       TORCH_CPU_ONLY=1 bench/setup.sh
# Plain `pip install torch` from PyPI pulls the CUDA build and its nvidia-* wheels: measured
# here, 87 s and a 5.4 GB venv (torch 2.15.0+cu132; the benchmark only uses the CPU).
# TORCH_CPU_ONLY=1 (experimental, not tried here) skips those dependencies with --no-deps;
# if `import torch` then fails for a missing CUDA library, use the plain install.
set -euo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
venv="$here/.venv"
python="${PYTHON:-python3}"

if [ ! -x "$venv/bin/python" ]; then
    "$python" -m venv "$venv"
fi
pip=("$venv/bin/python" -m pip --disable-pip-version-check)
"${pip[@]}" install --upgrade pip
"${pip[@]}" install numpy
if [ "${TORCH_CPU_ONLY:-0}" = "1" ]; then
    # torch's pure-Python dependencies, then torch itself without the CUDA wheels.
    "${pip[@]}" install filelock typing-extensions sympy networkx jinja2 fsspec
    "${pip[@]}" install --no-deps torch
else
    "${pip[@]}" install torch
fi
# The ONNX side: the exporter of tests/fixtures/onnx/export.py and onnxruntime for
# `bench/compare.sh onnx`.
"${pip[@]}" install onnx onnxruntime onnxscript
# pandas and pyarrow: the other side of bench/lerobot_bench.py.
"${pip[@]}" install pandas pyarrow
"$venv/bin/python" - <<'PY'
import numpy, onnxruntime, torch
print(f"numpy {numpy.__version__}, torch {torch.__version__}, "
      f"threads {torch.get_num_threads()}, cuda available {torch.cuda.is_available()}, "
      f"onnxruntime {onnxruntime.__version__}")
PY
du -sh "$venv" | awk '{print "venv size: " $1}'
