"""Calibrators, the uncertainty monitor, controllers, replays and live sessions of
conformal-teleop, computed in Rust. Every refused value raises CalibrationError
(a ValueError) with the Rust library's message."""

from os import PathLike
from typing import Any, Dict, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

__version__: str

ArrayLike = npt.ArrayLike
Path = Union[str, "PathLike[str]"]

class CalibrationError(ValueError):
    """A refused value, setting, file or step."""

def methods() -> List[str]:
    """The method names, the same strings as `cteleop replay --method`."""

class Interval:
    """A calibrated interval."""
    @property
    def lower(self) -> npt.NDArray[np.float64]: ...
    @property
    def upper(self) -> npt.NDArray[np.float64]: ...
    @property
    def bounded(self) -> bool: ...
    @property
    def kind(self) -> str:
        """"bounded", "unbounded" or "empty"."""
    @property
    def uncertainty(self) -> float:
        """U = ||upper - lower||_2 (paper eq. 11)."""

class Step:
    """What one observation did."""
    t: int
    err: bool
    score: float
    alpha: float
    lambda_: float
    uncertainty: float
    interval_size: float

class Calibrator:
    """An online calibrator of a quantile controller's intervals (any method of methods())."""
    def __init__(
        self,
        method: str = "acqr",
        dim: int = 7,
        alpha: Optional[float] = None,
        gamma: Optional[float] = None,
        **params: Any,
    ) -> None: ...
    @staticmethod
    def from_state(text: str) -> "Calibrator":
        """Resumes a calibrator from state()'s JSON, bit for bit."""
    @property
    def method(self) -> str: ...
    @property
    def spec(self) -> str:
        """The method and every parameter, as JSON."""
    @property
    def dim(self) -> int: ...
    def interval(self, lower: ArrayLike, mean: ArrayLike, upper: ArrayLike) -> Interval: ...
    def observe(
        self, intended: Optional[ArrayLike], label_prob: Optional[float] = None
    ) -> Optional[Step]:
        """Learns from the intended action (weighted by 1/label_prob when the step was
        asked with that probability); None ends the step without a label."""
    def warm_start(self, scores: ArrayLike) -> None: ...
    def run(
        self, lower: ArrayLike, mean: ArrayLike, upper: ArrayLike, intended: ArrayLike
    ) -> Dict[str, npt.NDArray[Any]]:
        """interval then observe for each of T rows of (T, dim) arrays: err, score, alpha,
        lambda_, uncertainty, interval_size (T,), lower, upper (T, dim)."""
    def state(self) -> str: ...

class Monitor:
    """The uncertainty monitor: flagged when U > beta."""
    def __init__(self, beta: float = 0.05) -> None: ...
    @property
    def beta(self) -> float: ...
    def check(self, interval: Interval) -> bool: ...
    def flags(self, uncertainty: ArrayLike) -> npt.NDArray[np.bool_]: ...

class Controller:
    """A controller loaded from a file."""
    def predict(
        self, states: ArrayLike, inputs: ArrayLike, exact: bool = True
    ) -> Tuple[npt.NDArray[np.float64], npt.NDArray[np.float64], npt.NDArray[np.float64]]:
        """(lower, mean, upper), each (N, A), for (N, S) states and (N, L) inputs; exact=False
        runs the batch through the training kernels (faster, within about 1e-5)."""
    @property
    def state_dim(self) -> int: ...
    @property
    def input_dim(self) -> int: ...
    @property
    def action_dim(self) -> int: ...
    @property
    def kind(self) -> str: ...
    @property
    def engine(self) -> str: ...
    @property
    def path(self) -> str: ...

def load_controller(path: Path) -> Controller:
    """Loads a .safetensors, .pt/.pth (with a .json sidecar: your own chain MLP) or .onnx file."""

def replay(
    model: Union[Path, Sequence[Path], Controller],
    data: Path,
    method: str = "acqr",
    paper_exact: bool = False,
    beta: float = 0.05,
    alpha: float = 0.1,
    gamma: Optional[float] = None,
    group: Optional[str] = None,
    query: str = "always",
    label_seed: int = 0,
    report: Optional[Path] = None,
) -> Dict[str, Any]:
    """cteleop replay: the same dict as `cteleop replay --json`. `query` and `label_seed`
    are `--query POLICY --label-seed N`: a step not asked ends with no label, the dict's
    `labels` counts the steps asked (of `n_steps`) and `query` names the policy. `report`
    is `--report DIR`: a self-contained HTML page of the replay written to
    DIR/report.html, its path in the dict's `report_html`."""

def published_runs(root: Optional[Path] = None) -> List[Dict[str, Any]]:
    """The authors' 27 published runs: replay's arguments for each, its label and results file."""

class Decision:
    """What a session decided for one step."""
    t: int
    uncertainty: float
    flagged: bool
    kind: str
    ask: bool
    """Whether the query policy asks for this step's intended action: feedback(intended);
    a step not asked ends with feedback(None)."""
    label_prob: float
    """p_t, the probability with which this step was going to be asked (1 under "always")."""
    @property
    def action(self) -> npt.NDArray[np.float64]: ...
    @property
    def lower(self) -> npt.NDArray[np.float64]: ...
    @property
    def upper(self) -> npt.NDArray[np.float64]: ...

class Session:
    """One user's live session: decide, act, feedback; optionally persisted in the
    store `cteleop serve` keeps: an SQLite file, or `postgres://...` (a build with
    the feature postgres), where the session is this process's while it lives.

    `query` says which steps ask for the intended action: "always" (the paper), "random:P",
    "flagged", "uncertainty:PMIN,PMAX" or "budget:LABELS,STEPS", its draws seeded by
    `label_seed` (a stored session keeps both); a bad policy raises CalibrationError naming
    it. A step not asked (`decision.ask` false) ends with feedback(None) or skip().

    `adapt` (True for the defaults, or a dict of every, epochs, lr, batch_size,
    replay_share, window, seed, wait) makes the controller learn its user: after every
    `every` answers a copy is fine-tuned on them and takes over at a step boundary.
    `adapt_replay` is the transitions CSV of the controller's training population, of
    which each round replays `replay_share` (needed when it is above 0, as by default).
    A persisted session keeps its versions and reopens deciding with the same weights."""
    def __init__(
        self,
        controller: Union[Controller, Path, None] = None,
        *,
        action_dim: Optional[int] = None,
        state_dim: int = 0,
        input_dim: int = 0,
        method: str = "acqr",
        alpha: Optional[float] = None,
        gamma: Optional[float] = None,
        beta: float = 0.05,
        query: str = "always",
        label_seed: int = 0,
        db: Optional[Union[str, Path]] = None,
        user: Optional[str] = None,
        db_password_file: Optional[Path] = None,
        adapt: Union[bool, Dict[str, Any], None] = None,
        adapt_replay: Optional[Union[str, Path]] = None,
        **params: Any,
    ) -> None: ...
    def decide(
        self,
        state: Optional[ArrayLike] = None,
        input: Optional[ArrayLike] = None,
        lower: Optional[ArrayLike] = None,
        mean: Optional[ArrayLike] = None,
        upper: Optional[ArrayLike] = None,
    ) -> Decision: ...
    def feedback(
        self,
        intended: Optional[ArrayLike],
        *,
        source: Optional[str] = None,
        answer: Optional[str] = None,
        seconds: Optional[float] = None,
    ) -> Optional[Step]:
        """Calibrates on the intended action of the pending step, which the query policy
        asked (a label for a step not asked is refused); None ends the step with no label
        and returns None."""
    def skip(self) -> None:
        """Ends the pending step with no label: feedback(None)."""
    def queries(self) -> Optional[str]: ...
    @property
    def steps(self) -> int:
        """Steps ended, with a label or without."""
    @property
    def asked(self) -> int:
        """Of steps, those the query policy asked for the intended action."""
    @property
    def settings(self) -> str: ...
    @property
    def id(self) -> Optional[int]: ...
    @property
    def adaptation(self) -> Optional[str]:
        """What the controller has learnt, as JSON (version, answers, took_over_at,
        training, refused); None when the session does not adapt."""
    @property
    def controller_version(self) -> int:
        """The version of the controller deciding now (0: the one given)."""
    def state(self) -> str: ...
