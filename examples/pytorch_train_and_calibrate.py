#!/usr/bin/env python3
"""Train a small quantile network in PyTorch on `cteleop generate` data, then calibrate it
online with conformal_teleop: the network stays yours (any architecture), the calibration,
the monitor and the saved per-user state are ours.

    cargo run --release -- generate --env goal --who train --out train.csv
    cargo run --release -- generate --env goal --who alice --out alice.csv
    python3 -m venv venv && venv/bin/pip install torch ./crates/teleop-py
    venv/bin/python examples/pytorch_train_and_calibrate.py --train train.csv --user alice.csv

The network maps state (7 joint angles) ++ the 2-axis joystick input to
[lower | mean | upper] of the 7 joint velocities, trained with the paper's loss (MSE of
the mean plus the pinball losses of the alpha/2 and 1 - alpha/2 quantiles). Not run by
CI (it needs torch).
"""

import argparse
import csv

import numpy as np
import torch
from torch import nn

import conformal_teleop as ct

S, L, A, ALPHA = 7, 2, 7, 0.1


def read(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    col = lambda p, n: np.array([[float(r[f"{p}{k}"]) for k in range(n)] for r in rows],
                                dtype=np.float32)
    return col("s", S), col("u", L), col("a", A)


def pinball(tau, q, y):
    u = y - q
    return torch.max(tau * u, (tau - 1) * u).mean()


def main():
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--train", required=True)
    p.add_argument("--user", required=True)
    p.add_argument("--epochs", type=int, default=30)
    p.add_argument("--beta", type=float, default=0.05)
    args = p.parse_args()
    torch.manual_seed(0)

    s, u, a = read(args.train)
    x, y = torch.from_numpy(np.hstack([s, u])), torch.from_numpy(a)
    net = nn.Sequential(nn.Linear(S + L, 64), nn.ReLU(), nn.Linear(64, 64), nn.ReLU(),
                        nn.Linear(64, 3 * A))
    opt = torch.optim.Adam(net.parameters(), lr=3e-3)
    for epoch in range(args.epochs):
        perm = torch.randperm(len(x))
        for b in range(0, len(x), 1024):
            i = perm[b:b + 1024]
            o = net(x[i])
            lo, mu, hi = o[:, :A], o[:, A:2 * A], o[:, 2 * A:]
            loss = (nn.functional.mse_loss(mu, y[i]) + pinball(ALPHA / 2, lo, y[i])
                    + pinball(1 - ALPHA / 2, hi, y[i]))
            opt.zero_grad()
            loss.backward()
            opt.step()
    print(f"trained on {len(x)} rows, final loss {loss.item():.5f}")

    # Online, step by step, as the person drives: predict with torch, calibrate with ct.
    s, u, a = read(args.user)
    cal, monitor = ct.Calibrator("acqr", dim=A, alpha=ALPHA), ct.Monitor(args.beta)
    errs, flags = 0, 0
    with torch.no_grad():
        for t in range(len(s)):
            o = net(torch.from_numpy(np.hstack([s[t], u[t]]))[None])[0].numpy()
            interval = cal.interval(o[:A], o[A:2 * A], o[2 * A:])   # float32 is fine
            flags += monitor.check(interval)                         # stop, or ask for help
            errs += cal.observe(a[t]).err                             # the intended action
    print(f"{len(s)} steps: coverage {1 - errs / len(s):.3f} (target {1 - ALPHA}), "
          f"{flags} flagged (U > {args.beta})")
    with open("alice_calibrator.json", "w") as f:                    # resume next session
        f.write(cal.state())
    print("saved the calibrator to alice_calibrator.json (ct.Calibrator.from_state resumes it)")


if __name__ == "__main__":
    main()
