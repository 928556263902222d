#!/usr/bin/env python3
"""Calibrate a published controller online from Python with conformal_teleop (numpy only;
nothing is trained).

    python3 -m venv venv && venv/bin/pip install ./crates/teleop-py
    venv/bin/python examples/python_calibrate.py                 # the GridWorld fixture
    venv/bin/python examples/python_calibrate.py \\
        --model ../shared/paper-data/models/7dof_goal_latent_prefs_acqr/epoch_final.safetensors \\
        --data ../shared/paper-data/goal7dof/latent_prefs/calib_alice.csv
    # or a controller of `cargo run --release -- reproduce --quick` (out/models/...)

It loads the controller, predicts every recorded step in one batch, calibrates the
intervals step by step with exact ACQR as the person's intended actions arrive, flags the
steps whose interval is too wide to act on (U > beta), saves the calibrator, resumes it
and checks the resumed one continues bit for bit; then replays the same file as `cteleop
replay` does (which starts a fresh calibrator on every trajectory, as the paper does).
GridWorld moves are whole cells, so try --beta 1 there.
"""

import argparse
import csv
import os

import numpy as np

import conformal_teleop as ct

HERE = os.path.dirname(os.path.abspath(__file__))
FIXTURES = os.path.join(HERE, "..", "tests", "fixtures", "paper-data")


def read_transitions(path, state_dim, input_dim, action_dim):
    """States, inputs and intended actions of a transitions CSV (columns s*, u*, a*)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    cols = lambda p, n: np.array([[float(r[f"{p}{k}"]) for k in range(n)] for r in rows])
    return cols("s", state_dim), cols("u", input_dim), cols("a", action_dim)


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--model", default=os.path.join(
        FIXTURES, "models", "2d_nav_latent_prefs_acqr", "epoch_final.safetensors"))
    p.add_argument("--data", default=os.path.join(
        FIXTURES, "gridworld", "latent_prefs", "calib_alice.csv"))
    p.add_argument("--method", default="acqr", choices=ct.methods())
    p.add_argument("--beta", type=float, default=0.05)
    args = p.parse_args()

    net = ct.load_controller(args.model)
    states, inputs, intended = read_transitions(
        args.data, net.state_dim, net.input_dim, net.action_dim)
    lower, mean, upper = net.predict(states, inputs)          # one batched call
    print(f"{net.engine} controller, {len(states)} steps of {args.data}")

    cal, monitor = ct.Calibrator(args.method, dim=net.action_dim, alpha=0.1), ct.Monitor(args.beta)
    half = len(states) // 2
    flagged = 0
    for t in range(half):                                     # the live loop
        interval = cal.interval(lower[t], mean[t], upper[t])
        flagged += monitor.check(interval)                    # stop, or ask for help
        cal.observe(intended[t])                              # what the person meant
    saved = cal.state()                                       # e.g. at the end of a session

    resumed = ct.Calibrator.from_state(saved)                 # the next session
    rest = resumed.run(lower[half:], mean[half:], upper[half:], intended[half:])
    cal.run(lower[half:], mean[half:], upper[half:], intended[half:])
    assert resumed.state() == cal.state(), "the resumed calibrator continues bit for bit"
    flagged += int(monitor.flags(rest["uncertainty"]).sum())
    coverage = 1.0 - rest["err"].mean()
    print(f"second half: coverage {coverage:.3f} (target 0.9); flagged {flagged} of "
          f"{len(states)} steps (U > {args.beta}); resumed bit for bit")

    report = ct.replay(args.model, args.data, method=args.method, beta=args.beta)
    print(f"cteleop replay (a fresh calibrator per trajectory, as the paper): coverage "
          f"{report['coverage']:.4f}, mean interval size {report['mean_interval_size']:.4f}, "
          f"{report['n_flagged']} flagged")


if __name__ == "__main__":
    main()
