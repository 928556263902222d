"""Shared fixtures: where the repository, the authors' data and the CLI are.

A test that needs the authors' data or the `cteleop` binary fails when `CI` is set and
the resource is missing; elsewhere it skips with a notice."""

import os
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
FIXTURES = ROOT / "tests" / "fixtures"


def _need(what, path):
    if path is not None and Path(path).exists():
        return Path(path)
    if os.environ.get("CI"):
        pytest.fail(f"{what} is missing (CI is set, so this fails instead of skipping)")
    pytest.skip(f"{what} is missing: skipped (it fails under CI)")


@pytest.fixture
def paper_data():
    env = os.environ.get("CTELEOP_PAPER_DATA")
    candidates = [env] if env else []
    candidates.append(str(ROOT.parent / "shared" / "paper-data"))
    found = next((c for c in candidates if (Path(c) / "README.md").is_file()), None)
    return _need("../shared/paper-data (the authors' data)", found)


@pytest.fixture
def cteleop():
    return _need("the cteleop binary (cargo build --release)",
                 os.environ.get("CTELEOP_BIN", str(ROOT / "target" / "release" / "cteleop")))
