"""Session(adapt=..., adapt_replay=...): the controller learns its user from the answers,
a persisted session reopens deciding with the same weights (issue 32), and bad settings
are refused with CalibrationError."""

import csv
import json

import pytest

import conformal_teleop as ct
from conftest import FIXTURES

GRID = FIXTURES / "paper-data" / "models" / "2d_nav_latent_prefs_acqr" / "epoch_final.safetensors"
POPULATION = FIXTURES / "paper-data" / "gridworld" / "latent_prefs" / "calib_alice.csv"
ADAPT = {"every": 10, "epochs": 3, "batch_size": 16, "wait": True}


def user(n):
    """A user who means the opposite of what the population did (the other goal)."""
    with open(POPULATION, newline="") as f:
        rows = list(csv.DictReader(f))[:n]
    return [([float(r["s0"]), float(r["s1"])], [float(r["u0"])],
             [-float(r["a0"]), -float(r["a1"])]) for r in rows]


def drive(session, rows, out):
    for s, u, a in rows:
        d = session.decide(s, u)
        out.append((d.action.tobytes(), d.lower.tobytes(), d.upper.tobytes(),
                    session.controller_version))
        session.feedback(a)


def test_an_adapting_session_learns_and_a_persisted_one_resumes_its_weights(tmp_path):
    rows = user(75)
    whole = ct.Session(GRID, adapt=ADAPT, adapt_replay=POPULATION)
    reference = []
    drive(whole, rows, reference)
    summary = json.loads(whole.adaptation)
    assert summary["refused"] == [], summary
    assert summary["version"] == whole.controller_version >= 5, summary
    assert summary["took_over_at"] == [10 * k for k in range(1, summary["version"] + 1)]
    assert json.loads(whole.settings)["adapt"]["every"] == 10
    # Without adaptation the same steps decide otherwise: the test can fail.
    fixed = []
    drive(ct.Session(GRID), rows, fixed)
    assert [r[0] for r in fixed[-20:]] != [r[0] for r in reference[-20:]]
    assert ct.Session(GRID).adaptation is None

    db = tmp_path / "live.db"
    cut = []
    first = ct.Session(GRID, db=db, user="bob", adapt=ADAPT, adapt_replay=POPULATION)
    drive(first, rows[:35], cut)
    del first
    again = ct.Session(GRID, db=db, user="bob", adapt=ADAPT, adapt_replay=POPULATION)
    assert again.steps == 35 and again.controller_version == reference[34][3]
    drive(again, rows[35:], cut)
    assert cut == reference, "resumed from SQLite with the same weights, bit for bit"
    assert json.loads(again.adaptation) == summary


def test_bad_adaptation_settings_are_refused():
    for adapt, match in [
        ({"evry": 5}, "evry"),
        ({"every": 0}, "adapt.every"),
        ({"replay_share": 0.95}, "adapt.replay_share"),
        ("often", "adapt: True, False, None or a dict"),
    ]:
        with pytest.raises(ct.CalibrationError, match=match):
            ct.Session(GRID, adapt=adapt, adapt_replay=POPULATION)
    with pytest.raises(ct.CalibrationError, match="adapt_replay"):
        ct.Session(GRID, adapt=True)  # replay_share 0.5 and no population
    with pytest.raises(ct.CalibrationError, match="give adapt too"):
        ct.Session(GRID, adapt_replay=POPULATION)
    with pytest.raises(ct.CalibrationError, match="quantile controller"):
        ct.Session(action_dim=2, adapt={"replay_share": 0.0})
    with pytest.raises(ct.CalibrationError):
        ct.Session(GRID, adapt=ADAPT, adapt_replay=FIXTURES / "missing.csv")
    assert ct.Session(GRID, adapt={"replay_share": 0.0}).controller_version == 0


def test_a_population_with_more_columns_replays_the_ones_the_controller_takes(tmp_path):
    """A simulator's population may hold more state columns than the controller takes:
    each round replays the first ones, and the decisions are those of the population cut
    by hand; one with fewer columns names the one missing."""
    with open(POPULATION, newline="") as f:
        rows = list(csv.DictReader(f))
    wide, narrow = tmp_path / "wide.csv", tmp_path / "narrow.csv"
    for path, fields in [(wide, ["t", "s0", "s1", "s2", "u0", "a0", "a1"]),
                         (narrow, ["t", "s0", "u0", "a0", "a1"])]:
        with open(path, "w", newline="") as f:
            w = csv.DictWriter(f, fieldnames=fields, extrasaction="ignore")
            w.writeheader()
            for r in rows:
                w.writerow({**r, "s2": "0.5"})
    same = tmp_path / "same.csv"
    with open(same, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=["t", "s0", "s1", "u0", "a0", "a1"], extrasaction="ignore")
        w.writeheader()
        w.writerows(rows)
    drives = []
    for population in [wide, same]:
        out = []
        drive(ct.Session(GRID, adapt=ADAPT, adapt_replay=population), user(30), out)
        drives.append(out)
    assert drives[0] == drives[1]
    assert drives[0][-1][3] >= 1, "a round took over"
    with pytest.raises(ct.CalibrationError, match="missing column `s1`"):
        ct.Session(GRID, adapt=ADAPT, adapt_replay=narrow)
