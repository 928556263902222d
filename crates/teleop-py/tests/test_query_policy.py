"""Query policies (issue 30) from Python: Session(query=, label_seed=) asks some steps,
labels only those and ends the rest with feedback(None); a stored session resumes asking
the same steps; replay(query=, label_seed=) as `cteleop replay --query --label-seed`."""

import json
import re
import subprocess

import numpy as np
import pytest

import conformal_teleop as ct
from conftest import FIXTURES

GRID = FIXTURES / "paper-data" / "models" / "2d_nav_latent_prefs_acqr"
GRID_DATA = FIXTURES / "paper-data" / "gridworld" / "latent_prefs" / "calib_alice.csv"


def _steps(n, seed, dim=3):
    rng = np.random.default_rng(seed)
    return [(rng.normal(size=dim) * 0.01, rng.normal(size=dim) * 0.01) for _ in range(n)]


def _drive(session, rows, skip_with_method=False):
    """Decides each (mean, intended) of `rows` on the caller's own predictions, labels the
    asked steps and ends the others with no label; each decision's (ask, label_prob)."""
    asks = []
    for k, (mean, y) in enumerate(rows):
        d = session.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
        asks.append((d.ask, d.label_prob))
        if d.ask:
            assert session.feedback(y) is not None
        elif skip_with_method and k % 2:
            assert session.skip() is None
        else:
            assert session.feedback(None) is None
    return asks


def test_a_random_policy_asks_some_steps_and_only_those_are_labelled():
    rows = _steps(80, 1)
    s = ct.Session(action_dim=3, method="pid", query="random:0.3", label_seed=5)
    cal = ct.Calibrator("pid", dim=3)
    asked = 0
    for mean, y in rows:
        d = s.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
        i = cal.interval(mean - 0.01, mean, mean + 0.01)
        assert np.array_equal(d.lower, i.lower) and d.label_prob == 0.3
        assert isinstance(d.ask, bool) and f"ask={str(d.ask).lower()}" in repr(d)
        if d.ask:
            asked += 1
            assert s.feedback(y).score == cal.observe(y, label_prob=0.3).score
            continue
        # A label for a step the policy did not ask is refused, and nothing changes.
        before = (s.state(), s.steps, s.asked)
        with pytest.raises(ct.CalibrationError, match=rf"step {d.t} was not asked.*feedback\(None\)"):
            s.feedback(y)
        assert (s.state(), s.steps, s.asked) == before
        # The step is still pending: it ends with no label.
        assert s.feedback(None) is None
        assert cal.observe(None) is None
    assert 12 <= asked <= 40, asked
    assert (s.steps, s.asked) == (80, asked)
    assert s.state() == cal.state(), "the same steps as the calibrator weighted by 1/p"
    assert json.loads(s.settings)["query"] == "random:0.3"
    with pytest.raises(ct.CalibrationError):
        s.feedback(None)  # nothing pending
    with pytest.raises(ct.CalibrationError):
        s.skip()
    # Another seed asks other steps; the same seed the same ones.
    again = _drive(ct.Session(action_dim=3, method="pid", query="random:0.3", label_seed=5), rows)
    other = _drive(ct.Session(action_dim=3, method="pid", query="random:0.3", label_seed=6), rows)
    assert sum(a for a, _ in again) == asked and again != other


def test_always_asks_every_step_and_an_unanswered_step_ends_with_no_label():
    (mean, y), = _steps(1, 2)
    s = ct.Session(action_dim=3, method="pid")
    d = s.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
    assert (d.ask, d.label_prob) == (True, 1.0)
    assert "query" not in json.loads(s.settings), "the default is left out, as the server's"
    assert s.feedback(None) is None, "asked, not answered"
    assert (s.steps, s.asked) == (1, 1)
    # The published loops need every label.
    paper = ct.Session(action_dim=3, method="acqr-paper")
    paper.decide(lower=mean - 0.01, mean=mean, upper=mean + 0.01)
    with pytest.raises(ct.CalibrationError):
        paper.feedback(None)
    assert paper.steps == 0
    assert paper.feedback(y) is not None


def test_a_resumed_stored_session_asks_the_same_steps(tmp_path):
    db = tmp_path / "live.db"
    rows = _steps(60, 3)
    opts = dict(action_dim=3, method="persistent-pid", query="random:0.3", label_seed=2)
    whole = ct.Session(**opts)
    all_asks = _drive(whole, rows)
    first = ct.Session(**opts, db=db, user="alice")
    head = _drive(first, rows[:25], skip_with_method=True)
    sid, asked = first.id, first.asked
    del first
    # Another policy or seed would ask other steps of the logged ones: refused.
    for other in [dict(query="random:0.5"), dict(label_seed=3), dict(query="always")]:
        with pytest.raises(ct.CalibrationError, match="query policy"):
            ct.Session(**{**opts, **other}, db=db, user="alice")
    again = ct.Session(**opts, db=db, user="alice")
    assert (again.id, again.steps, again.asked) == (sid, 25, asked)
    tail = _drive(again, rows[25:])
    assert head + tail == all_asks
    assert 0 < again.asked < 60 and again.asked == whole.asked
    assert again.state() == whole.state(), "resumed with its unlabelled steps bit for bit"
    q = json.loads(again.queries())
    assert q["steps"] == 60


@pytest.mark.parametrize("bad", ["never", "", "random", "random:0", "random:1.5",
                                 "random:nan", "uncertainty:0.5", "uncertainty:0.9,0.1",
                                 "budget:0,100", "budget:25,10", "always:1"])
def test_a_bad_query_policy_is_refused_by_name_and_changes_nothing(tmp_path, bad):
    db = tmp_path / "live.db"
    named = re.escape(f'query="{bad}"')
    with pytest.raises(ValueError, match=named):
        ct.Session(action_dim=3, method="pid", query=bad)
    with pytest.raises(ct.CalibrationError, match=named):
        ct.Session(action_dim=3, method="pid", query=bad, db=db, user="ana")
    assert not db.exists(), "refused before the store was opened"
    s = ct.Session(action_dim=3, method="pid", query="random:0.5", db=db, user="ana")
    _drive(s, _steps(5, 4))
    state = s.state()
    del s
    with pytest.raises(ct.CalibrationError, match=named):
        ct.Session(action_dim=3, method="pid", query=bad, db=db, user="ana")
    again = ct.Session(action_dim=3, method="pid", query="random:0.5", db=db, user="ana")
    assert (again.steps, again.state()) == (5, state)
    with pytest.raises(ct.CalibrationError, match=named):
        ct.replay(GRID / "epoch_final.safetensors", GRID_DATA, method="pid", query=bad)


def test_a_published_loop_refuses_any_policy_but_always():
    with pytest.raises(ct.CalibrationError, match=r"random:0\.5.*acqr-paper"):
        ct.Session(action_dim=3, method="acqr-paper", query="random:0.5")
    with pytest.raises(ct.CalibrationError, match="query"):
        ct.replay(GRID / "epoch_final.safetensors", GRID_DATA, method="acqr",
                  paper_exact=True, query="random:0.5")


def test_replay_asks_by_a_query_policy_as_the_cli(cteleop, tmp_path):
    model = GRID / "epoch_final.safetensors"
    every = ct.replay(model, GRID_DATA, method="pid")
    assert (every["query"], every["labels"]) == ("always", every["n_steps"])
    r = ct.replay(model, GRID_DATA, method="pid", query="random:0.5", label_seed=3)
    assert r["query"] == "random:0.5" and r["n_steps"] == every["n_steps"]
    assert 0.4 * r["n_steps"] < r["labels"] < 0.6 * r["n_steps"], r["labels"]
    assert ct.replay(model, GRID_DATA, method="pid", query="random:0.5", label_seed=3) == r
    other = ct.replay(model, GRID_DATA, method="pid", query="random:0.5", label_seed=4)
    assert other["labels"] != r["labels"] or other["coverage"] != r["coverage"]
    out = tmp_path / "cli.json"
    subprocess.run([str(cteleop), "replay", "--model", str(model), "--data", str(GRID_DATA),
                    "--method", "pid", "--query", "random:0.5", "--label-seed", "3",
                    "--json", str(out)], check=True, capture_output=True)
    assert json.loads(out.read_text()) == r
