#!/usr/bin/env python3
"""Calibrate your own controller through conformal-teleop: it runs here, in
your own loop; the server calibrates its intervals, flags the inputs it
cannot map confidently and keeps the user's calibration across sessions.

Your controller can be anything that gives, for a robot state and a joystick
input, a lower bound, a point prediction and an upper bound per action
dimension: a PyTorch or JAX network, an ONNX runtime, a hand-written policy.
Here it is a small numpy MLP with a quantile head (random weights; load your
own with --weights W.npz holding W1, b1, W2, b2, W3, b3).

    # terminal 1: the server (loopback only by default)
    cargo run --release -- serve --db live.db
    # terminal 2 (needs numpy):
    python3 examples/own_controller.py --user alice --steps 500

Per step: predict (lower, mean, upper) yourself, send them with `decide`;
execute the returned action, or stop when `flagged` (U_t > beta); once the
intended action is known, send it with `feedback`. The session opened with
`"predictor": "client"` needs no model file on the server.
"""

import argparse
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from python_client import Http, WebSocket  # noqa: E402  (standard library only)

STATE, INPUT, ACTION = 7, 2, 7


class QuantileMlp:
    """state ++ input -> [lower | mean | upper] (the paper's output layout)."""

    def __init__(self, weights=None, seed=0):
        if weights:
            w = np.load(weights)
            self.layers = [(w["W1"], w["b1"]), (w["W2"], w["b2"]), (w["W3"], w["b3"])]
        else:
            rng = np.random.default_rng(seed)
            sizes = [STATE + INPUT, 32, 32, 3 * ACTION]
            self.layers = [
                (rng.normal(0, 0.3 / math.sqrt(a), (b, a)), np.zeros(b))
                for a, b in zip(sizes[:-1], sizes[1:])
            ]

    def __call__(self, state, joystick):
        x = np.concatenate([state, joystick])
        for i, (w, b) in enumerate(self.layers):
            x = w @ x + b
            if i < len(self.layers) - 1:
                x = np.tanh(x)
        lo, mean, hi = x[:ACTION], x[ACTION : 2 * ACTION], x[2 * ACTION :]
        # Quantile heads as offsets below and above the mean.
        return mean - 0.01 - np.abs(lo) * 0.01, mean, mean + 0.01 + np.abs(hi) * 0.01


def main():
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--server", default="http://127.0.0.1:8787")
    p.add_argument("--user", default="alice")
    p.add_argument("--method", default="persistent-pid")
    p.add_argument("--beta", type=float, default=0.25)
    p.add_argument("--steps", type=int, default=300)
    p.add_argument("--weights", help="an .npz with W1, b1, W2, b2, W3, b3")
    p.add_argument("--transport", choices=["ws", "http"], default="ws")
    p.add_argument("--token", default=os.environ.get("CTELEOP_TOKEN"))
    args = p.parse_args()

    url = args.server.split("//", 1)[-1]
    host, _, port = url.partition(":")
    port = int(port or 8787)
    http = Http(host, port, args.token)
    info = http.call(
        "POST",
        "/v1/sessions",
        {"user": args.user, "predictor": "client", "action_dim": ACTION,
         "state_dim": STATE, "input_dim": INPUT, "method": args.method, "beta": args.beta},
    )
    sid = info["session"]
    print(f"session {sid} for {args.user}: {info['method']}, {info['steps']} steps so far")

    controller = QuantileMlp(args.weights)
    rng = np.random.default_rng(1)
    state = np.zeros(STATE)
    stream = WebSocket(host, port, f"/v1/sessions/{sid}/stream") if args.transport == "ws" else None
    flagged = covered = 0
    for k in range(args.steps):
        joystick = np.array([math.cos(0.05 * k), math.sin(0.03 * k)]) * 0.5
        lower, mean, upper = controller(state, joystick)
        msg = {"state": state.tolist(), "input": joystick.tolist(),
               "lower": lower.tolist(), "mean": mean.tolist(), "upper": upper.tolist()}
        if stream:
            d = stream.call({"type": "decide", **msg})
        else:
            d = http.call("POST", f"/v1/sessions/{sid}/decide", msg)
        if d.get("type") == "error":
            raise RuntimeError(d)
        flagged += bool(d["flagged"])  # U_t > beta: here the robot would stop or ask
        # The action the person meant, known after the fact (made up here).
        intended = np.asarray(d["action"]) + rng.normal(0, 0.015, ACTION)
        fb = {"action": intended.tolist(), "t": d["t"]}
        s = stream.call({"type": "feedback", **fb}) if stream else http.call(
            "POST", f"/v1/sessions/{sid}/feedback", fb)
        if s.get("type") == "error":
            raise RuntimeError(s)
        covered += not s["err"]
        state = state + 0.1 * np.asarray(d["action"])
    if stream:
        stream.close()
    n = max(args.steps, 1)
    print(f"{args.steps} steps: coverage {covered / n:.3f}, flagged {flagged / n:.1%}")


if __name__ == "__main__":
    main()
