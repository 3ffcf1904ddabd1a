"""Signal Temporal Logic over a run's signals, evaluated with rtamt (discrete time, offline).

The signals (:data:`SIGNALS`), one value per sample t_n = n dt, in m and
m/s: ``distance`` (least pairwise distance), ``margin`` (min_i d_i,nn - c_i), ``obstacle_margin``
(min over agents and obstacles of the clearance minus b_i; +inf without obstacles),
``velocity_error`` (max_i |v_i - v*|) and ``speed`` (max_i |v_i|). Time bounds in a specification
are in seconds: ``always[0:2] (margin >= 0)``. The robustness is the quantitative semantics at
t = 0: positive when the run satisfies the specification, negative when it violates it.

rtamt speaks on the root logger and through Python warnings (an undeclared variable, its parser's
imports); none of it reaches the terminal. What it says about a specification that does not parse
is part of the one-line error; what it says about one that does is one swarmfield warning when
the study is checked, and goes to this module's logger (``swarmfield.studies.stl``, debug) when a
run is evaluated.
"""

from __future__ import annotations

import contextlib
import io
import logging
import math
import re
import warnings
from collections.abc import Iterator

import numpy as np

from swarmfield.errors import ScenarioError, SwarmfieldWarning, one_line
from swarmfield.extras import require
from swarmfield.sensing.obstacles import ObstacleGeometry

__all__ = ["SIGNALS", "parse_stl", "check_time_bounds", "signals_of", "robustness"]

#: The signals an STL specification of ``falsify`` may name, one value per sample (m, m/s):
#: ``distance`` the least pairwise distance, ``margin`` min_i (d_i,nn - c_i) (the security
#: margin at that sample), ``obstacle_margin`` min over agents and obstacles of (clearance - b_i)
#: (+inf without obstacles), ``velocity_error`` max_i |v_i - v*|, ``speed`` max_i |v_i|.
SIGNALS = ("distance", "margin", "obstacle_margin", "velocity_error", "speed")

_log = logging.getLogger(__name__)


class _Keep(logging.Handler):
    def __init__(self, into: list[str]):
        super().__init__(logging.DEBUG)
        self.into = into

    def emit(self, record: logging.LogRecord) -> None:
        self.into.append(record.getMessage())


@contextlib.contextmanager
def _captured() -> Iterator[list[str]]:
    """Everything rtamt logs or warns inside the block, kept in the list yielded (in order), not printed.

    The root logger's handlers are swapped for one that keeps, for the block only: rtamt logs with
    ``logging.warning``, which would otherwise print (and configure the root logger for good).
    """
    said: list[str] = []
    root = logging.getLogger()
    handlers = root.handlers[:]
    root.handlers = [_Keep(said)]
    printed = io.StringIO()  # antlr's parser prints its token errors straight to stderr
    try:
        with warnings.catch_warnings(record=True) as caught, contextlib.redirect_stderr(printed):
            warnings.simplefilter("always")
            try:
                yield said
            finally:
                said.extend(
                    str(w.message) for w in caught if not issubclass(w.category, (DeprecationWarning, ImportWarning))
                )
    finally:
        root.handlers = handlers
        said.extend(line.strip() for line in printed.getvalue().splitlines() if line.strip())


def _spec(text: str, dt: float):
    rtamt = require("rtamt", "falsify.stl")
    spec = rtamt.StlDiscreteTimeOfflineSpecification()
    for name in SIGNALS:
        spec.declare_var(name, "float")
    spec.set_sampling_period(dt, "s", 0.1)
    spec.spec = text
    return spec


#: The largest number a specification may hold (a time bound in s, or a threshold in m or m/s):
#: rtamt turns time bounds into sample counts, and one beyond this overflows or never ends.
MAX_STL_NUMBER = 1e9

_NUMBER = re.compile(r"(?<![A-Za-z_0-9.])(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?")


def _check_numbers(text: str, label: str) -> None:
    """Refuse a number that is not finite or beyond :data:`MAX_STL_NUMBER`, before rtamt sees it."""
    for token in _NUMBER.findall(text):
        value = float(token)
        if not math.isfinite(value) or value > MAX_STL_NUMBER:
            raise ScenarioError(label, f"{token} is not a finite number up to {MAX_STL_NUMBER:g} (s, m or m/s)")


_INTERVAL = re.compile(r"\[\s*([^\]:]*?)\s*:\s*([^\]]*?)\s*\]")


def check_time_bounds(text: str, duration: float, label: str = "falsify.stl") -> None:
    """Refuse a time bound beyond the run's ``duration`` (s): the run has no samples there, and rtamt
    holds a buffer of bound / dt samples per operator (a bound of 1e6 s is gigabytes); and an interval
    that ends before it begins (rtamt takes it, and its robustness has no samples to take)."""
    for pair in _INTERVAL.findall(text):
        for token in pair:
            try:
                value = float(token)
            except ValueError:
                continue  # not a number: rtamt's parser says what is wrong with it
            if value > duration * (1 + 1e-9):
                raise ScenarioError(
                    label, f"time bound {token} s is beyond the run's duration ({duration:g} s): no sample lies there"
                )
        try:
            low, high = (float(t) for t in pair)
        except ValueError:
            continue
        if low > high:
            raise ScenarioError(
                label, f"the interval [{pair[0]}:{pair[1]}] ends before it begins: give [low:high] with low <= high"
            )


def parse_stl(text: str, label: str = "falsify.stl", dt: float = 0.001, warn: bool = True):
    """The parsed rtamt specification; :class:`ScenarioError` naming ``label`` when it does not parse,
    with what rtamt said. With ``warn``, what rtamt says of a specification that parses is one
    :class:`~swarmfield.errors.SwarmfieldWarning`; otherwise it goes to this module's debug log."""
    _check_numbers(text, label)
    failed = None
    with _captured() as said:
        spec = _spec(text, dt)
        try:
            spec.parse()
        except Exception as exc:  # noqa: BLE001 - rtamt raises its own exception types
            failed = exc
    if failed is not None:
        why = str(failed).strip() or type(failed).__name__
        if isinstance(failed, KeyError):  # rtamt's KeyError of a name it does not know
            why = f"unknown signal {why}"
        detail = f" (rtamt: {'; '.join(said)})" if said else ""
        raise ScenarioError(label, f"not an STL specification over {', '.join(SIGNALS)}: {why}{detail}") from None
    if said:
        if warn:
            warnings.warn(SwarmfieldWarning(f"{label}: rtamt: {one_line('; '.join(said), 300)}"), stacklevel=2)
        else:
            _log.debug("rtamt on %r: %s", text, "; ".join(said))
    return spec


def signals_of(result) -> dict[str, np.ndarray]:
    """The signals of one recorded run (positions and velocities recorded at every sample)."""
    x, v = result.positions, result.velocities  # (S, N, 3)
    S, N, _ = x.shape
    if N >= 2:
        r = x[:, :, None, :] - x[:, None, :, :]
        d = np.sqrt(np.einsum("sijk,sijk->sij", r, r))
        d[:, np.arange(N), np.arange(N)] = np.inf
        d = np.where(np.isnan(d), np.inf, d)
        nn = d.min(axis=2)
        distance = nn.min(axis=1)
        margin = (nn - np.asarray(result.security_distance)[None]).min(axis=1)
    else:
        distance = margin = np.full(S, np.inf)
    obstacles = np.asarray(result.obstacles).reshape(-1, 3)
    if len(obstacles):
        scn = result.scenario
        if scn is not None and scn.shaped_obstacles:  # the surfaces, as the obstacle metric measures them
            surface = ObstacleGeometry.of(scn.obstacles).distances(x)
        else:
            r = x[:, :, None, :] - obstacles[None, None]
            surface = np.sqrt(np.einsum("snmk,snmk->snm", r, r))
        surface = np.where(np.isnan(surface), np.inf, surface)
        obstacle = (surface - np.asarray(result.obstacle_clearance)[None, :, None]).min(axis=(1, 2))
    else:
        obstacle = np.full(S, np.inf)
    vt = np.asarray(result.target_velocity)
    err = v - (vt if vt.shape == v.shape else vt[:, None, :] if vt.ndim == 2 else vt)
    return {
        "distance": distance,
        "margin": margin,
        "obstacle_margin": obstacle,
        "velocity_error": np.sqrt(np.einsum("snk,snk->sn", err, err)).max(axis=1),
        "speed": np.sqrt(np.einsum("snk,snk->sn", v, v)).max(axis=1),
    }


def robustness(text: str, result) -> float:
    """The robustness of specification ``text`` on one recorded run, at t = 0."""
    spec = parse_stl(text, dt=float(result.dt), warn=False)
    sig = signals_of(result)
    t = np.asarray(result.t, dtype=np.float64)
    big = 1e300  # rtamt's arithmetic on inf gives NaN in places: a finite stand-in for "no obstacle"
    data = {"time": t.tolist(), **{k: np.clip(np.nan_to_num(a, nan=-big), -big, big).tolist() for k, a in sig.items()}}
    with _captured() as said:
        out = spec.evaluate(data)
    if said:
        _log.debug("rtamt on %r: %s", text, "; ".join(said))
    return float(out[0][1])
