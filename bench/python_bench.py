#!/usr/bin/env python3
"""The Python package beside plain numpy and PyTorch, side by side in one run.

    bench/setup.sh && bench/.venv/bin/pip install ./crates/teleop-py
    bench/.venv/bin/python bench/python_bench.py [--reps N] [--write BENCHMARKS.md]

(a) `Calibrator.run` over 1e5 steps of the published ACQR loop ("acqr-paper") against a
    straightforward numpy implementation of the same loop (score, quantile of all scores
    so far with np.partition, alpha update, every step);
(b) the per-step cost of `interval` + `observe` called from Python;
(c) `Controller.predict` on a batch of 4096 against PyTorch's forward of the same network
    and weights (torch.no_grad, 1 thread), with `exact=False` (the batched training
    kernels) and with the default `exact=True` (the control loop's exact pass, row by row).
Each is repeated `--reps` times, alternating which side runs first; the table gives medians
and the ratio of medians. With --write it replaces the "Python package (issue 16)" section
of that file.
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np
import torch
from torch import nn

import conformal_teleop as ct

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
SECTION = "## Python package (issue 16)"
A = 7


def data(t, seed=0):
    rng = np.random.default_rng(seed)
    mean = rng.normal(size=(t, A)) * 0.01
    half = 0.004 + 0.002 * rng.random(size=(t, A))
    y = mean + rng.normal(size=(t, A)) * 0.004
    return mean - half, mean, mean + half, y


def numpy_acqr(lower, mean, upper, y, alpha=0.1, gamma=0.005, eps=0.001):
    """The published ACQR loop, written plainly in numpy."""
    scores = np.empty(len(y))
    alpha_t, lam, errs = alpha, 1.0, 0
    for t in range(len(y)):
        d_hi = np.maximum(upper[t] - mean[t], eps)
        d_lo = np.maximum(mean[t] - lower[t], eps)
        lo, hi = mean[t] - lam * d_lo, mean[t] + lam * d_hi
        err = bool(np.any((y[t] < lo) | (y[t] > hi)))
        errs += err
        scores[t] = np.max(np.maximum((y[t] - mean[t]) / d_hi, (mean[t] - y[t]) / d_lo))
        n = t + 1
        q = min(max(1.0 - alpha_t, 0.0), 1.0)
        k = min(int(q * (1 + 1 / n) * n), n - 1)
        lam = np.partition(scores[:n], k)[k]
        alpha_t += gamma * (alpha - err)
    return errs


def paper_net():
    return nn.Sequential(nn.Linear(9, 30), nn.GELU(), nn.Linear(30, 30), nn.GELU(),
                         nn.Linear(30, 6), nn.Tanh(), nn.Linear(6, 30), nn.GELU(),
                         nn.Linear(30, 30), nn.GELU(), nn.Linear(30, 21))


def timed(fn):
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--reps", type=int, default=5)
    p.add_argument("--steps", type=int, default=100_000)
    p.add_argument("--paper-data", default=os.path.join(ROOT, "..", "shared", "paper-data"))
    p.add_argument("--write")
    args = p.parse_args()
    torch.set_num_threads(1)
    rows = []

    # (a) run over 1e5 steps vs numpy
    lo, me, hi, y = data(args.steps)
    ours, theirs = [], []
    for r in range(args.reps):
        order = [0, 1] if r % 2 == 0 else [1, 0]
        for side in order:
            if side == 0:
                ours.append(timed(lambda: ct.Calibrator("acqr-paper", dim=A).run(lo, me, hi, y)))
            else:
                theirs.append(timed(lambda: numpy_acqr(lo, me, hi, y)))
    rows.append((f"`Calibrator.run`, {args.steps:,} steps of the published ACQR loop",
                 f"{statistics.median(ours) * 1e3:.1f} ms",
                 f"numpy loop {statistics.median(theirs):.2f} s",
                 statistics.median(theirs) / statistics.median(ours), ">= 100x"))

    # (b) per-step interval + observe from Python
    n = 100_000
    lo, me, hi, y = data(n, seed=1)
    lo, me, hi, y = ([r for r in x] for x in (lo, me, hi, y))
    per_step = []
    for _ in range(args.reps):
        cal = ct.Calibrator("acqr", dim=A)

        def loop():
            for t in range(n):
                cal.interval(lo[t], me[t], hi[t])
                cal.observe(y[t])

        per_step.append(timed(loop) / n * 1e6)
    rows.append(("`interval` + `observe` per step from Python (exact ACQR, 7 dims)",
                 f"{statistics.median(per_step):.2f} µs", "", None, "<= 3 µs"))

    # (c) predict on 4096 vs torch forward, the same network
    model = os.path.join(args.paper_data, "models", "7dof_goal_latent_prefs_acqr",
                         "epoch_final.safetensors")
    net = ct.load_controller(model)
    tnet = paper_net().eval()
    tnet.load_state_dict({k.replace("enc.", ""): v for k, v in torch.load(
        model.replace(".safetensors", ".pt"), map_location="cpu", weights_only=True).items()})
    rng = np.random.default_rng(2)
    states, inputs = rng.normal(size=(4096, 7)), rng.normal(size=(4096, 2))
    x = torch.from_numpy(np.hstack([states, inputs]).astype(np.float32))
    with torch.no_grad():
        me_torch = tnet(x)[:, 7:14].numpy()
    for exact in (False, True):
        me_ours = net.predict(states, inputs, exact=exact)[1]
        agree = float(np.max(np.abs(me_ours - me_torch)))
        ours, theirs = [], []
        for r in range(args.reps):
            for side in ([0, 1] if r % 2 == 0 else [1, 0]):
                if side == 0:
                    ours.append(min(timed(lambda: net.predict(states, inputs, exact=exact))
                                    for _ in range(5)))
                else:
                    def fwd():
                        with torch.no_grad():
                            tnet(x)
                    theirs.append(min(timed(fwd) for _ in range(5)))
        how = ("exact=True: the control loop's exact pass, row by row" if exact else
               "exact=False: the training kernels, one batch")
        rows.append((f"`Controller.predict`, batch of 4096, {how} (largest difference from "
                     f"torch's mean: {agree:.1e})", f"{statistics.median(ours) * 1e3:.2f} ms",
                     f"PyTorch forward, 1 thread: {statistics.median(theirs) * 1e3:.2f} ms",
                     statistics.median(theirs) / statistics.median(ours),
                     "" if exact else ">= 1x"))

    md = [SECTION, "",
          "Generated by `bench/.venv/bin/python bench/python_bench.py --write BENCHMARKS.md` "
          f"(conformal_teleop {ct.__version__}, numpy {np.__version__}, torch "
          f"{torch.__version__}, {args.reps} repetitions alternating sides, medians; "
          f"load {' '.join(open('/proc/loadavg').read().split()[:3])} at the end).", "",
          "| what | ours | beside | speed-up | target |", "|---|---|---|---|---|"]
    for what, a, b, ratio, target in rows:
        md.append(f"| {what} | {a} | {b} | {'' if ratio is None else f'{ratio:,.1f}x'} | {target} |")
    text = "\n".join(md) + "\n"
    print(text)
    if args.write:
        sys.path.insert(0, HERE)
        from report import replace_section
        replace_section(args.write, SECTION, text)

if __name__ == "__main__":
    sys.exit(main())
