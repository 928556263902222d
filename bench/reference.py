#!/usr/bin/env python3
"""Our Python reference of the published conformal-teleop pipeline, timed.

Written from the algorithm in ../shared/paper-data/README.md ("How the published numbers
were computed"), not from the authors' code:

  (a) the per-step calibration loop in numpy: score, full sort of all scores at every step
      (as published), index quantile, interval, alpha update; timed per step with n scores
      held (a ring buffer of n, so n stays constant, as the Rust side's window of n);
  (b) the PyTorch network of the same shape, Linear(9,30) GELU Linear(30,30) GELU
      Linear(30,6) Tanh Linear(6,30) GELU Linear(30,30) GELU Linear(30,21): single-input
      forward time under torch.no_grad on 1 and 2 threads, and Adam training throughput
      (MSE + pinball loss) at batch 4064 and 256 on 2 threads;
  (c) the whole decision of one control step (forward + calibrate + monitor) and the
      replay of every published run end to end (read CSV, load safetensors, replay).

Prints one JSON document on stdout, records shaped like the Rust side's `teleop-bench`:
{"group", "case", "implementation", "metric", "unit", "samples", "notes"}.

  (d) onnxruntime's single-input call (1 thread) on the committed ONNX fixtures
      (`onnx`, not part of `all`: it needs onnxruntime, from bench/setup.sh).

Usage: bench/.venv/bin/python bench/reference.py [all|calib|forward|decision|train|replay|onnx]...
       [--quick] [--reps N] [--paper-data DIR]
"""

import argparse
import csv
import json
import math
import os
import struct
import sys
import time

import numpy as np
import torch
from torch import nn

ALPHA, GAMMA, EPS = 0.1, 0.005, 0.001


# ---------------------------------------------------------------------------- timing


def timed(reps, fn, target_s=0.2, max_iters=10_000_000):
    """One warm-up repetition sizes the batch so a repetition takes about target_s, then
    `reps` repetitions; returns (iters, [ns per call, one per repetition])."""
    iters, start = 1, time.perf_counter()
    fn()
    one = max(time.perf_counter() - start, 1e-9)
    iters = int(min(max(target_s / one, 1), max_iters))
    for _ in range(iters):  # warm-up repetition
        fn()
    samples = []
    for _ in range(reps):
        start = time.perf_counter()
        for _ in range(iters):
            fn()
        samples.append((time.perf_counter() - start) * 1e9 / iters)
    return iters, samples


def record(group, case, impl, samples, notes, metric="time_per_iter", unit="ns"):
    return {"group": group, "case": case, "implementation": impl, "metric": metric,
            "unit": unit, "samples": samples, "notes": notes}


# ------------------------------------------------------- (a) the published calibration loop


def synthetic_scores(n):
    """The same held-out scores as the Rust side: ((i * 7919) % 1000) / 250."""
    return ((np.arange(n, dtype=np.int64) * 7919) % 1000).astype(np.float64) / 250.0


def synthetic_truths():
    """The same 1000 truths as the Rust side (all dimensions equal)."""
    k = np.arange(1000, dtype=np.int64)
    return ((k * 2_654_435_761) % 1000).astype(np.float64) * 4e-5 - 0.02


class PublishedAcqr:
    """The published per-step loop. `capacity` scores are held in a ring buffer once it is
    full (so n stays constant in the benchmark); a trajectory replay grows it from empty."""

    def __init__(self, capacity, calibrate=True, beta=0.05):
        self.buf = np.empty(capacity, dtype=np.float64)
        self.n = 0
        self.pos = 0
        self.calibrate = calibrate
        self.beta = beta
        self.reset()

    def reset(self):
        self.n = 0
        self.pos = 0
        self.alpha = 0.1
        self.q = 0.9
        self.lam = 1.0

    def warm_start(self, scores):
        self.buf[: len(scores)] = scores
        self.n = len(scores)
        self.pos = len(scores) % len(self.buf)

    def interval(self, lo, mean, hi):
        """Built before the truth is seen: [mean - lambda d_lo, mean + lambda d_hi]."""
        self.d_hi = np.maximum(hi - mean, EPS)
        self.d_lo = np.maximum(mean - lo, EPS)
        self.mean = mean
        self.lower = mean - self.lam * self.d_lo
        self.upper = mean + self.lam * self.d_hi
        self.u = float(np.linalg.norm(self.upper - self.lower))
        self.width = float(np.mean(self.upper - self.lower))
        return self.u > self.beta  # the monitor's flag

    def observe(self, y):
        err = bool(np.any((y < self.lower) | (y > self.upper)))
        s = float(np.max(np.maximum((y - self.mean) / self.d_hi, (self.mean - y) / self.d_lo)))
        s = round(s + 0.005, 2)
        if self.calibrate:
            self.buf[self.pos] = s
            self.pos = (self.pos + 1) % len(self.buf)
            self.n = min(self.n + 1, len(self.buf))
            n = self.n
            srt = np.sort(self.buf[:n])  # the full sort of every score, every step
            self.lam = float(srt[min(math.floor(self.q * (1 + 1 / n) * n), n - 1)])
        self.alpha += GAMMA * (ALPHA - (1.0 if err else 0.0))
        self.q = min(max(1.0 - self.alpha, 0.0), 1.0)
        return err


def bench_calibration(ns, reps):
    lo, mean, hi = np.full(7, -0.01), np.zeros(7), np.full(7, 0.01)
    truths = [np.full(7, t) for t in synthetic_truths()]
    out = []
    for n in ns:
        cal = PublishedAcqr(n)
        cal.warm_start(synthetic_scores(n))
        k = [0]

        def step():
            k[0] = (k[0] + 1) % len(truths)
            cal.interval(lo, mean, hi)
            cal.observe(truths[k[0]])

        iters, samples = timed(reps, step, target_s=0.1 if n < 1_000_000 else 0.3)
        out.append(record("calibration_step", f"n={n}", "numpy", samples,
                          {"iters": iters, "sort": "np.sort of all n scores every step"}))
    return out


# ---------------------------------------------------------------- (b) the PyTorch network


def make_net(in_dim=9, hidden=30, bottleneck=6, out_dim=21):
    """The paper's six-layer net; module names match the authors' files (enc.0 ... enc.10)."""
    net = nn.Module()
    net.enc = nn.Sequential(
        nn.Linear(in_dim, hidden), nn.GELU(), nn.Linear(hidden, hidden), nn.GELU(),
        nn.Linear(hidden, bottleneck), nn.Tanh(), nn.Linear(bottleneck, hidden), nn.GELU(),
        nn.Linear(hidden, hidden), nn.GELU(), nn.Linear(hidden, out_dim))
    return net.enc


def bench_forward(reps):
    torch.manual_seed(1)
    net = make_net().eval()
    x = torch.randn(1, 9)
    out = []
    for threads in (1, 2):
        torch.set_num_threads(threads)

        def fwd():
            with torch.no_grad():
                net(x)

        iters, samples = timed(reps, fwd)
        out.append(record("forward", "single_input_7dof", f"torch_{threads}t", samples,
                          {"iters": iters, "threads": threads, "torch": torch.__version__}))
    torch.set_num_threads(2)
    return out


def bench_onnx(reps):
    """onnxruntime's single-input call (Python, 1 thread, sequential) on the committed ONNX
    fixtures and their inputs: the paper's network and a residual LayerNorm graph."""
    import onnxruntime as ort
    fixtures = os.path.join(os.path.dirname(os.path.abspath(__file__)), "../tests/fixtures/onnx")
    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    out = []
    for name, case in (("goal_acqr", "paper_network_fast_path"),
                       ("residual", "residual_layernorm_tract")):
        sess = ort.InferenceSession(os.path.join(fixtures, f"{name}.onnx"), opts,
                                    providers=["CPUExecutionProvider"])
        with open(os.path.join(fixtures, f"{name}.json")) as f:
            rows = np.asarray(json.load(f)["inputs"], dtype=np.float32)
        feeds = [{"x": rows[i:i + 1]} for i in range(len(rows))]
        k = [0]

        def call():
            k[0] = (k[0] + 1) % len(feeds)
            sess.run(None, feeds[k[0]])

        iters, samples = timed(reps, call)
        out.append(record("onnx", case, "onnxruntime_1t", samples,
                          {"iters": iters, "threads": 1, "onnxruntime": ort.__version__,
                           "api": "InferenceSession.run, one (1, 9) float32 input"}))
    return out


def quantile_loss(o, y, a=7, alpha=ALPHA):
    lo, mu, hi = o[:, :a], o[:, a:2 * a], o[:, 2 * a:]

    def pinball(tau, q):
        u = y - q
        return torch.max(tau * u, (tau - 1) * u).mean()

    return nn.functional.mse_loss(mu, y) + pinball(alpha / 2, lo) + pinball(1 - alpha / 2, hi)


def bench_training(batches, threads, reps):
    torch.set_num_threads(threads)
    g = torch.Generator().manual_seed(0)
    x = torch.rand(4064, 9, generator=g) * 2 - 1
    y = torch.rand(4064, 7, generator=g) * 0.02 - 0.01
    out = []
    for batch in batches:
        torch.manual_seed(1)
        net = make_net()
        opt = torch.optim.Adam(net.parameters(), lr=1e-3)
        sets = [(b * batch, (b + 1) * batch) for b in range(max(4064 // batch, 1))]
        k = [0]

        def step():
            k[0] = (k[0] + 1) % len(sets)
            s, e = sets[k[0]]
            opt.zero_grad()
            loss = quantile_loss(net(x[s:e]), y[s:e])
            loss.backward()
            opt.step()

        iters, samples = timed(reps, step, target_s=0.3)
        out.append(record("training", f"batch={batch}", f"torch_{threads}t",
                          [batch / (ns * 1e-9) for ns in samples],
                          {"threads": threads, "steps_per_rep": iters,
                           "ms_per_step_median": float(np.median(samples)) * 1e-6},
                          metric="samples_per_second", unit="samples/s"))
    return out


# -------------------------------------------------------------- (c) decision and replay


def bench_decision(ns, reps):
    """Forward (torch, 1 thread, as a control loop's single input) + the published
    calibration step with n scores held + the monitor, then the update."""
    torch.set_num_threads(1)
    torch.manual_seed(1)
    net = make_net().eval()
    rng = np.random.default_rng(0)
    xs = [torch.from_numpy(rng.uniform(-1, 1, (1, 9)).astype(np.float32)) for _ in range(64)]
    ys = [rng.uniform(-0.01, 0.01, 7).astype(np.float32) for _ in range(64)]
    out = []
    for n in ns:
        cal = PublishedAcqr(n)
        cal.warm_start(synthetic_scores(n))
        k = [0]

        def step():
            k[0] = (k[0] + 1) % len(xs)
            with torch.no_grad():
                o = net(xs[k[0]])[0].numpy()
            cal.interval(o[:7], o[7:14], o[14:])
            cal.observe(ys[k[0]])

        iters, samples = timed(reps, step, target_s=0.1 if n < 1_000_000 else 0.3)
        out.append(record("decision", f"n={n}", "torch+numpy", samples,
                          {"iters": iters, "threads": 1}))
    torch.set_num_threads(2)
    return out


def read_safetensors(path):
    """The safetensors format: u64 header length, JSON header, raw little-endian data."""
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8:8 + n])
    data = raw[8 + n:]
    out = {}
    for name, t in header.items():
        if name == "__metadata__":
            continue
        assert t["dtype"] == "F32", (path, name, t["dtype"])
        s, e = t["data_offsets"]
        out[name] = torch.from_numpy(np.frombuffer(data[s:e], dtype="<f4").reshape(t["shape"]).copy())
    return out


def load_net(path):
    w = read_safetensors(path)
    in_dim, hidden = w["enc.0.weight"].shape[1], w["enc.0.weight"].shape[0]
    net = make_net(in_dim, hidden, w["enc.4.weight"].shape[0], w["enc.10.weight"].shape[0])
    net.load_state_dict({k[len("enc."):]: v for k, v in w.items()})
    return net.eval()


def read_transitions(path, group=None):
    """Rows of a transitions CSV: id columns, t, s*, u*, a* (extra trailing cells ignored);
    trajectories split where the ids change or t restarts."""
    with open(path, newline="") as f:
        rows = csv.reader(f)
        header = next(rows)
        body = list(rows)
    col = {h: i for i, h in enumerate(header)}
    ids = [c for c in ("user", "session", "episode", "group", "traj") if c in col]
    if group is not None:
        body = [r for r in body if int(r[col["group"]]) == int(group)]
    fam = lambda p: [col[h] for h in header if h.startswith(p) and h[len(p):].isdigit()]
    s_cols, u_cols, a_cols = fam("s"), fam("u"), fam("a")
    arr = np.array([[float(r[i]) for i in s_cols + u_cols + a_cols] for r in body])
    key = [tuple(r[col[c]] for c in ids) for r in body]
    t = [int(float(r[col["t"]])) for r in body] if "t" in col else None
    starts = [0] + [i for i in range(1, len(body))
                    if key[i] != key[i - 1] or (t is not None and t[i] <= t[i - 1])]
    ranges = list(zip(starts, starts[1:] + [len(body)]))
    ns, nu = len(s_cols), len(u_cols)
    return arr[:, :ns], arr[:, ns:ns + nu], arr[:, ns + nu:], ranges


PUBLISHED = [  # (env, context, data dir, model prefix, beta, users)
    ("gridworld", "latent_prefs", "gridworld/latent_prefs", "2d_nav_latent_prefs", 1.5, ["alice", "bob"]),
    ("gridworld", "control_prec", "gridworld/control_prec", "2d_nav_controlprec", 1.0, ["alice"]),
    ("goal", "latent_prefs", "goal7dof/latent_prefs", "7dof_goal_latent_prefs", 0.05, ["alice", "bob"]),
    ("goal", "control_prec", "goal7dof/control_prec", "7dof_goal_controlprec", 0.05, ["alice"]),
    ("cup", "latent_prefs", "cup7dof/latent_prefs", "7dof_cup_latent_prefs", 0.15, ["alice", "bob"]),
    ("cup", "control_prec", "cup7dof/control_prec", "7dof_cup_controlprec", 0.12, ["alice"]),
]
CUP_GROUPS = {"alice": "010", "bob": "009"}


def replay_run(root, env, context, data_dir, prefix, beta, method, user):
    group = CUP_GROUPS[user] if (env, context) == ("cup", "latent_prefs") else None
    s_all, u_all, a_all, ranges = read_transitions(
        os.path.join(root, data_dir, f"calib_{user}.csv"), group)
    model_dir = os.path.join(root, "models", f"{prefix}_{method}")
    if method == "ensemble":
        nets = [load_net(os.path.join(model_dir, f"remapping_{i}_epoch_final.safetensors"))
                for i in range(5)]
    else:
        nets = [load_net(os.path.join(model_dir, "epoch_final.safetensors"))]
    out_dim, in_dim = nets[0][-1].out_features, nets[0][0].in_features
    a = out_dim // (2 if method == "ensemble" else 3)
    s_dim = a  # 7-DoF: 7 joint angles; GridWorld: the 2-D position
    x_all = np.concatenate([s_all[:, :s_dim], u_all[:, :in_dim - s_dim]], axis=1).astype(np.float32)
    y_all = a_all[:, :a].astype(np.float32)
    errs, widths = [], []
    longest = max(e - s for s, e in ranges)
    cal = PublishedAcqr(longest, calibrate=(method == "acqr"), beta=beta)
    with torch.no_grad():
        for s, e in ranges:
            cal.reset()
            for i in range(s, e):
                x = torch.from_numpy(x_all[i:i + 1])
                y = y_all[i]
                if method == "ensemble":
                    outs = np.stack([n(x)[0].numpy() for n in nets])  # (M, 2A)
                    mu_m, var_m = outs[:, :a], outs[:, a:]
                    combined = np.mean(mu_m * mu_m + var_m)  # over members and dimensions
                    mu = np.mean(mu_m, axis=0)
                    hw = np.sqrt(combined - mu * mu)
                    errs.append(not bool(np.all((y >= mu - hw) & (y <= mu + hw))))
                    widths.append(float(np.mean(hw)))
                else:
                    o = nets[0](x)[0].numpy()
                    cal.interval(o[:a], o[a:2 * a], o[2 * a:])
                    errs.append(cal.observe(y))
                    widths.append(cal.width)
    coverage = 1.0 - float(np.mean(errs))
    with open(os.path.join(root, "results", f"{prefix}_{method}",
                           f"{method}_calibration_results_{user}.json")) as f:
        published = float(json.load(f)["coverage"])
    return len(errs), coverage, published


def bench_replay(root, reps):
    samples, details = [], None
    for _ in range(reps):
        start = time.perf_counter()
        runs = []
        for env, context, data_dir, prefix, beta, users in PUBLISHED:
            for method in ("acqr", "qr", "ensemble"):
                for user in users:
                    steps, cov, pub = replay_run(root, env, context, data_dir, prefix, beta,
                                                 method, user)
                    runs.append({"run": f"{env}/{context}/{method}/{user}", "steps": steps,
                                 "coverage": cov, "published_coverage": pub})
        samples.append(time.perf_counter() - start)
        details = runs
    matches = sum(abs(r["coverage"] - r["published_coverage"]) < 1e-12 for r in details)
    return [record("replay", "all_published_runs", "torch+numpy", samples,
                   {"runs": len(details), "steps": sum(r["steps"] for r in details),
                    "coverage_matches": matches, "per_run": details,
                    "forward": "per step, single input, as in a live control loop"},
                   metric="wall_time", unit="s")]


# ---------------------------------------------------------------------------------- main


def find_paper_data():
    here = os.path.dirname(os.path.abspath(__file__))
    for p in (os.environ.get("CTELEOP_PAPER_DATA"), os.path.join(here, "../../shared/paper-data"),
              "../shared/paper-data"):
        if p and os.path.isfile(os.path.join(p, "README.md")):
            return p
    return None


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("what", nargs="*", default=["all"],
                   choices=["all", "calib", "forward", "decision", "train", "replay", "onnx"])
    p.add_argument("--quick", action="store_true")
    p.add_argument("--reps", type=int, default=7)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--paper-data")
    args = p.parse_args()
    wants = lambda k: ("all" in args.what and k != "onnx") or k in args.what
    root = args.paper_data or find_paper_data()
    ns = [1_000, 10_000] if args.quick else [1_000, 10_000, 100_000, 1_000_000]
    records, extra = [], {}
    if wants("calib"):
        records += bench_calibration(ns, args.reps)
    if wants("forward"):
        records += bench_forward(args.reps)
    if wants("decision"):
        records += bench_decision([1_000, 1_000_000], args.reps)
    if wants("train"):
        records += bench_training([4064, 256], args.threads, args.reps)
        if args.threads != 1:  # far less sensitive to other processes on a shared machine
            records += bench_training([4064, 256], 1, args.reps)
    if wants("onnx"):
        records += bench_onnx(args.reps)
    if wants("replay"):
        if root is None:
            extra["replay"] = "skipped: no paper data"
        else:
            records += bench_replay(root, 1 if args.quick else min(args.reps, 3))
    json.dump({"implementation": "python", "python": sys.version.split()[0],
               "numpy": np.__version__, "torch": torch.__version__, "quick": args.quick,
               "reps": args.reps, "paper_data": root, "records": records, "extra": extra},
              sys.stdout, indent=1)
    print()


if __name__ == "__main__":
    main()
