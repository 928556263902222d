"""load_controller, replay (against the CLI and the published numbers) and Session."""

import json
import os
import subprocess
import urllib.error
import urllib.request

import numpy as np
import pytest

import conformal_teleop as ct
from conftest import FIXTURES

GRID = FIXTURES / "paper-data" / "models" / "2d_nav_latent_prefs_acqr"
GRID_DATA = FIXTURES / "paper-data" / "gridworld" / "latent_prefs" / "calib_alice.csv"


def test_a_controller_predicts_in_batches_as_row_by_row():
    net = ct.load_controller(GRID / "epoch_final.safetensors")
    assert (net.state_dim, net.input_dim, net.action_dim) == (2, 1, 2)
    assert (net.engine, net.kind) == ("paper-network", "quantile")
    rng = np.random.default_rng(1)
    states, inputs = rng.integers(0, 24, size=(64, 2)).astype(np.float64), np.ones((64, 1))
    lo, me, hi = net.predict(states, inputs)
    assert lo.shape == me.shape == hi.shape == (64, 2)
    for k in (0, 17, 63):
        one = net.predict(states[k:k + 1], inputs[k:k + 1])
        assert all(np.array_equal(a[0], b[k]) for a, b in zip(one, (lo, me, hi)))
    fast = net.predict(states, inputs, exact=False)
    for a, b in zip(fast, (lo, me, hi)):
        assert np.max(np.abs(a - b) / (1 + np.abs(b))) < 2e-5
    with pytest.raises(ct.CalibrationError, match="row 3"):
        bad = states.copy()
        bad[3, 1] = np.inf
        net.predict(bad, inputs, exact=False)
    pt = ct.load_controller(GRID / "epoch_final.pt")
    assert all(np.array_equal(a, b) for a, b in zip(pt.predict(states, inputs), (lo, me, hi)))
    f32 = net.predict(np.asfortranarray(states.astype(np.float32)), inputs.astype(np.float32))
    assert np.array_equal(f32[1], me)
    with pytest.raises(ValueError, match=r"states: expected shape \(T, 2\), got \(64, 3\)"):
        net.predict(np.ones((64, 3)), inputs)
    with pytest.raises(ValueError, match=r"inputs: expected shape \(64, 1\)"):
        net.predict(states, np.ones((63, 1)))
    with pytest.raises(ct.CalibrationError, match="row 5"):
        bad = states.copy()
        bad[5, 0] = np.nan
        net.predict(bad, inputs)
    for name in ("missing.safetensors", "README.md"):
        with pytest.raises(ct.CalibrationError, match=name.split(".")[0]):
            ct.load_controller(FIXTURES / "paper-data" / name)


def test_replay_takes_the_clis_settings_and_reproduces_a_published_gridworld_run():
    r = ct.replay(GRID / "epoch_final.safetensors", GRID_DATA, method="acqr",
                  paper_exact=True, beta=0.05)
    published = json.loads((FIXTURES / "paper-data" / "results" / "2d_nav_latent_prefs_acqr"
                            / "acqr_calibration_results_alice.json").read_text())
    assert r["coverage"] == float(published["coverage"])
    assert r["method"] == "acqr-paper" and r["paper_exact"]
    assert r["predictor"]["engine"] == "paper-network"
    for bad, needle in [
        (dict(method="nope"), "unknown calibration method"),
        (dict(method="pid", paper_exact=True), "paper-exact"),
        (dict(alpha=2.0), "alpha"),
        (dict(group="no-such-group"), "group"),
    ]:
        with pytest.raises(ct.CalibrationError, match=needle):
            ct.replay(GRID / "epoch_final.safetensors", GRID_DATA, **bad)
    with pytest.raises(ct.CalibrationError, match="missing.csv"):
        ct.replay(GRID / "epoch_final.safetensors", GRID_DATA.with_name("missing.csv"))


def test_replay_writes_a_report_of_the_run_as_the_cli(tmp_path):
    # report=DIR is `cteleop replay --report DIR` (issue 33, item 5): one self-contained page.
    r = ct.replay(GRID / "epoch_final.safetensors", GRID_DATA, method="acqr", beta=0.05,
                  report=tmp_path / "page")
    page = tmp_path / "page" / "report.html"
    assert r["report_html"] == str(page)
    html = page.read_text()
    for section in ["Summary", "Coverage over time", "Intervals per action dimension"]:
        assert f">{section}</h2>" in html, section
    assert f"{r['n_flagged']} of {r['n_steps']} at beta = 0.05" in html
    assert "<script" not in html and 'src="http' not in html
    assert "report_html" not in ct.replay(GRID / "epoch_final.safetensors", GRID_DATA)


def test_replay_reads_every_recording_format_the_cli_reads(tmp_path):
    # The published GridWorld run as a NumPy archive (state, input, action and
    # an episode per trajectory) replays as its CSV does.
    rows = np.genfromtxt(GRID_DATA, delimiter=",", names=True)
    npz = tmp_path / "calib_alice.npz"
    np.savez(npz, state=np.stack([rows["s0"], rows["s1"]], axis=1),
             input=rows["u0"][:, None], action=np.stack([rows["a0"], rows["a1"]], axis=1),
             episode=(rows["episode"] * 1000 + rows["traj"]).astype(np.int64))
    from_csv = ct.replay(GRID / "epoch_final.safetensors", GRID_DATA, method="acqr",
                         paper_exact=True, beta=0.05)
    from_npz = ct.replay(GRID / "epoch_final.safetensors", npz, method="acqr",
                         paper_exact=True, beta=0.05)
    for k in ["n_steps", "coverage", "mean_interval_size", "n_flagged"]:
        assert from_npz[k] == from_csv[k], k
    with pytest.raises(ct.CalibrationError, match="state"):
        bad = tmp_path / "bad.npz"
        np.savez(bad, nothing=np.zeros(3))
        ct.replay(GRID / "epoch_final.safetensors", bad)


def test_all_27_published_runs_through_replay_equal_the_cli(paper_data, cteleop, tmp_path):
    runs = ct.published_runs(paper_data)
    assert len(runs) == 27
    for run in runs:
        ours = ct.replay(run["model"], run["data"], method=run["method"], beta=run["beta"],
                         group=run["group"])
        models = run["model"] if isinstance(run["model"], list) else [run["model"]]
        out = tmp_path / "cli.json"
        cmd = [str(cteleop), "replay", "--data", str(run["data"]), "--method", run["method"],
               "--beta", str(run["beta"]), "--json", str(out)]
        for m in models:
            cmd += ["--model", str(m)]
        if run["group"]:
            cmd += ["--group", run["group"]]
        subprocess.run(cmd, check=True, capture_output=True)
        assert ours == json.loads(out.read_text()), run["label"]
        published = json.loads(open(run["results"]).read())
        assert ours["coverage"] == float(published["coverage"]), run["label"]


def test_a_session_on_a_controller_steps_as_a_calibrator_on_its_predictions():
    net = ct.load_controller(GRID / "epoch_final.safetensors")
    s = ct.Session(net, method="pid", beta=0.05)
    cal = ct.Calibrator("pid", dim=2)
    rng = np.random.default_rng(3)
    for t in range(40):
        state, inp = rng.integers(0, 24, size=2).astype(float), np.ones(1)
        d = s.decide(state, inp)
        lo, me, hi = (x[0] for x in net.predict(state[None], inp[None]))
        i = cal.interval(lo, me, hi)
        assert np.array_equal(d.lower, i.lower) and np.array_equal(d.action, me)
        assert d.flagged == (i.uncertainty > 0.05) and d.t == t
        y = me + rng.normal(size=2) * 0.3
        assert s.feedback(y).score == cal.observe(y).score
    assert s.state() == cal.state() and s.steps == 40
    with pytest.raises(ct.CalibrationError):
        s.feedback(np.zeros(2))  # no pending decision
    with pytest.raises(ct.CalibrationError, match="state and input only"):
        s.decide([1.0, 2.0], [1.0], lower=[0, 0], mean=[0, 0], upper=[1, 1])
    with pytest.raises(ct.CalibrationError):
        s.decide([1.0], [1.0])
    assert s.steps == 40


def test_a_session_on_your_own_predictions_persists_and_resumes(tmp_path):
    db = tmp_path / "live.db"
    rng = np.random.default_rng(4)
    steps = [(rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01) for _ in range(60)]

    def drive(session, rows):
        for mean, y in rows:
            session.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
            session.feedback(y)

    whole = ct.Session(action_dim=3, method="persistent-acqr")
    drive(whole, steps)
    first = ct.Session(action_dim=3, method="persistent-acqr", db=db, user="alice")
    drive(first, steps[:25])
    sid = first.id
    del first
    again = ct.Session(action_dim=3, method="persistent-acqr", db=db, user="alice")
    assert again.id == sid and again.steps == 25
    drive(again, steps[25:])
    assert again.state() == whole.state(), "resumed from SQLite bit for bit"
    with pytest.raises(ct.CalibrationError, match="lower, mean and upper"):
        again.decide([], [])
    with pytest.raises(ct.CalibrationError):
        ct.Session(action_dim=3, method="pid", db=db, user="alice")  # another method
    with pytest.raises(ct.CalibrationError):
        ct.Session(action_dim=3, db=db)  # db without user
    with pytest.raises(ct.CalibrationError):
        ct.Session()


def test_a_stored_session_logs_where_feedback_came_from_and_its_queries(tmp_path):
    s = ct.Session(action_dim=2, method="pid", beta=0.0, db=tmp_path / "q.db", user="ann")
    mean = np.array([0.01, -0.02])
    for source, answer in [("decided", None), ("query", "goal:blue"), ("query", None), (None, None)]:
        # (the client asked at the second step: its answer holds for the third)
        s.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
        s.feedback(mean + 0.002, source=source, answer=answer, seconds=None if answer is None else 2.5)
    # A refused origin changes nothing: the decision stays pending, no step is logged.
    s.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
    for bad in [
        dict(source="robot"),
        dict(answer="goal:blue"),
        dict(answer="goal blue", seconds=1.0),
        dict(answer="goal:blue", seconds=float("nan")),
        dict(source="person", answer="goal:blue", seconds=1.0),
    ]:
        with pytest.raises(ValueError):
            s.feedback(mean, **bad)
    assert s.steps == 4
    q = json.loads(s.queries())
    assert (q["steps"], q["count"], q["seconds_per_query"]) == (4, 1, 2.5)
    assert q["queries"][0]["answer"] == "goal:blue" and q["queries"][0]["t"] == 1
    assert q["sources"] == {"decided": 1, "person": 0, "query": 2, "unstated": 1}
    s.feedback(mean)  # the pending decision is still there
    assert s.steps == 5
    assert ct.Session(action_dim=2, method="pid").queries() is None  # in memory: no log


def test_the_numpy_example_runs_as_written():
    import sys
    example = FIXTURES.parent.parent / "examples" / "python_calibrate.py"
    out = subprocess.run([sys.executable, str(example), "--beta", "1"], check=True,
                         capture_output=True, text=True).stdout
    assert "resumed bit for bit" in out and "coverage" in out, out



def test_an_onnx_controller_predicts_as_the_network_it_was_exported_from(paper_data):
    onnx = FIXTURES / "onnx" / "goal_acqr.onnx"
    if not os.environ.get("CTELEOP_PY_ONNX"):
        with pytest.raises(ct.CalibrationError, match="--features onnx"):
            ct.load_controller(onnx)
        pytest.skip("built without the onnx feature: .ci/run reinstalls with it "
                    "(MATURIN_PEP517_ARGS=\"--features onnx\") and sets CTELEOP_PY_ONNX=1")
    net = ct.load_controller(onnx)
    assert (net.engine, net.kind, net.action_dim) == ("onnx-fast-path", "quantile", 7)
    paper = ct.load_controller(paper_data / "models" / "7dof_goal_latent_prefs_acqr"
                               / "epoch_final.safetensors")
    rng = np.random.default_rng(6)
    states, inputs = rng.normal(size=(50, 7)), rng.normal(size=(50, 2))
    for a, b in zip(net.predict(states, inputs), paper.predict(states, inputs)):
        assert np.array_equal(a, b)
    tract = ct.load_controller(FIXTURES / "onnx" / "residual.onnx")
    assert tract.engine == "onnx-tract"
    assert all(x.shape == (50, 7) for x in tract.predict(states, inputs))
    with pytest.raises(ct.CalibrationError, match="states"):
        tract.predict(states[:, :3], inputs)


class _Served:
    """A `cteleop serve` on `db`, on a free loopback port, stopped on exit."""

    def __init__(self, cteleop, db):
        self.proc = subprocess.Popen(
            [str(cteleop), "serve", "--addr", "127.0.0.1:0", "--db", str(db)],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line.startswith("listening on http://"):
            self.proc.kill()
            raise AssertionError(f"serve did not start: {line!r} {self.proc.stderr.read()}")
        self.base = line.split()[2]

    def call(self, method, path, body=None):
        data = None if body is None else json.dumps(body).encode()
        req = urllib.request.Request(self.base + path, data=data, method=method,
                                     headers={"content-type": "application/json"})
        try:
            with urllib.request.urlopen(req, timeout=20) as r:
                return r.status, json.loads(r.read())
        except urllib.error.HTTPError as e:
            return e.code, json.loads(e.read() or b"null")

    def step(self, sid, steps):
        """Decides and feeds back each (mean, intended) of `steps` with the
        client's own predictions; the calibrator state after them."""
        for mean, y in steps:
            code, d = self.call("POST", f"/v1/sessions/{sid}/decide", {
                "lower": list(mean - 0.01), "mean": list(mean), "upper": list(mean + 0.01)})
            assert code == 200, d
            code, f = self.call("POST", f"/v1/sessions/{sid}/feedback", {"action": list(y)})
            assert code == 200, f
        code, state = self.call("GET", f"/v1/sessions/{sid}/state")
        assert code == 200, state
        return state

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.proc.terminate()
        self.proc.wait(timeout=20)


def _resumes(db, user, sid, served_state, steps, done):
    """A Python session on `db` resumes `user`'s session `sid` where the server left
    it (`done` steps, its calibrator `served_state`), then calibrates the rest of
    `steps`."""
    again = ct.Session(action_dim=3, method="persistent-pid", db=db, user=user)
    assert again.id == sid and again.steps == done
    assert json.loads(again.state()) == served_state["calibrator"]
    for mean, y in steps[done:]:
        again.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
        again.feedback(y)
    return again


def test_a_python_session_and_a_running_server_share_one_sqlite_file(tmp_path, cteleop):
    """Python, then `cteleop serve`, then Python again on the same file and user: one
    calibration, continued bit for bit; while one writer has the file, the other is
    refused and nothing changes."""
    db = tmp_path / "shared.db"
    rng = np.random.default_rng(5)
    steps = [(rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01) for _ in range(45)]
    whole = ct.Session(action_dim=3, method="persistent-pid")
    for mean, y in steps:
        whole.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
        whole.feedback(y)

    first = ct.Session(action_dim=3, method="persistent-pid", db=db, user="alice")
    for mean, y in steps[:15]:
        first.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
        first.feedback(y)
    with pytest.raises(subprocess.CalledProcessError):
        # The Python session holds the writer's lock: a server on the same file refuses.
        subprocess.run([str(cteleop), "serve", "--addr", "127.0.0.1:0", "--db", str(db)],
                       check=True, capture_output=True, timeout=30)
    sid = first.id
    del first

    with _Served(cteleop, db) as served:
        with pytest.raises(ct.CalibrationError, match="lock|in use|another"):
            ct.Session(action_dim=3, method="persistent-pid", db=db, user="alice")
        code, opened = served.call("POST", "/v1/sessions", {
            "user": "alice", "predictor": "client", "action_dim": 3,
            "method": "persistent-pid"})
        assert code == 200, opened
        assert opened["session"] == sid and opened["steps"] == 15, opened
        served_state = served.step(sid, steps[15:30])

    again = _resumes(db, "alice", sid, served_state, steps, 30)
    assert again.state() == whole.state(), "Python, server, Python: one calibration"


def test_a_python_session_resumes_from_postgres_what_a_killed_server_wrote(postgres, cteleop):
    """`cteleop serve --db postgres://...` steps a user and is SIGKILLed; `ct.Session(db=)`
    on the same database is refused while the dead server's lease lasts (with how long to
    wait), then resumes the calibration bit for bit. A wheel without the feature says which
    one to build."""
    if not os.environ.get("CTELEOP_PY_POSTGRES"):
        with pytest.raises(ct.CalibrationError, match="features postgres"):
            ct.Session(action_dim=3, method="persistent-pid", db=postgres, user="ana")
        return
    rng = np.random.default_rng(9)
    steps = [(rng.normal(size=3) * 0.01, rng.normal(size=3) * 0.01) for _ in range(40)]
    served = _Served(cteleop, postgres)
    try:
        code, opened = served.call("POST", "/v1/sessions", {
            "user": "ana", "predictor": "client", "action_dim": 3, "method": "persistent-pid"})
        assert code == 200, opened
        sid = opened["session"]
        served_state = served.step(sid, steps[:25])
    finally:
        served.proc.kill()
        served.proc.wait(timeout=20)
    try:
        ct.Session(action_dim=3, method="persistent-pid", db=postgres, user="ana")
        raise AssertionError("the dead server's lease should still hold the session")
    except ct.CalibrationError as e:
        assert "elsewhere" in str(e), e
        wait_ms = int(str(e).split("try again in ")[1].split(" ms")[0])
    assert wait_ms <= 1500
    import time
    time.sleep(wait_ms / 1000 + 0.05)
    again = _resumes(postgres, "ana", sid, served_state, steps, 25)
    assert again.steps == 40
