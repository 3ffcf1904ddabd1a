"""The contract check of a metric (:func:`check_metric`)."""

from __future__ import annotations

import copy

import numpy as np

from swarmfield.metrics.base import Metric, context_of_record
from swarmfield.metrics.sample import Samples
from swarmfield.metrics.summary import summary
from swarmfield.registry import METRICS
from swarmfield.testing.common import (
    AGENTS,
    _Check,
    _load,
    _registered,
    _ring,
    _same,
    _sample,
    _scenario,
    _simulate,
    _Suffixed,
    _typed,
    _values,
)


def check_metric(cls) -> None:
    """Run the metric class ``cls`` through the contract of :class:`swarmfield.metrics.base.Metric`.

    Checks: it subclasses ``Metric``; ``keys`` are names and ``table``, ``per_agent``,
    ``structured``, ``flags`` and ``counts`` name only keys; over a run (two swarms, one obstacle)
    ``result`` gives every key, a scalar of its declared type (a bool, an int, a finite float or
    None); the accumulator fed the record one sample at a time gives what it gives fed it whole; a
    run recorded in part (its metrics on the fly) gives what its whole record gives; each swarm of a
    batch gives what it gives run alone; ``columns`` of the values is a mapping of them; the same run
    twice gives the same values.

    Raises
    ------
    AssertionError
        Naming the metric and the step that failed.
    """

    check = _Check("metric", METRICS, cls)
    check.that(
        isinstance(cls, type) and issubclass(cls, Metric), "class", "a metric subclasses swarmfield.metrics.base.Metric"
    )
    keys = cls.keys
    check.that(
        isinstance(keys, tuple) and bool(keys) and all(isinstance(k, str) for k in keys),
        "keys",
        f"must be a non-empty tuple of names, got {keys!r}",
    )
    check.that(len(set(keys)) == len(keys), "keys", f"names a key twice: {keys!r}")
    for attr in ("table", "per_agent", "structured", "flags", "counts"):
        extra = sorted(set(getattr(cls, attr)) - set(keys))
        check.that(not extra, attr, f"names {extra}, which are not among keys {keys}")
    for key in METRICS.names():
        other = METRICS.get(key)
        if other is not cls:
            clash = sorted(set(other.keys) & set(keys))
            check.that(not clash, "keys", f"{clash} are the keys of the registered metric {key!r} too")

    rng = np.random.default_rng(5)
    starts = [_ring(AGENTS, 3.0, False, rng) for _ in range(2)]
    x, v = np.stack([s[0] for s in starts]), np.stack([s[1] for s in starts])
    plain = _scenario("thesis", x=x[0], v=v[0])
    plain["duration"] = 0.3
    # behind the filter with imperfect sensing: the filter's, the sensing's and the failsafe's samples
    guarded = {**copy.deepcopy(plain), "sensing": {"position_noise": 0.05, "noise": "uniform", "latency": 2}}
    guarded["controller"]["safety"] = "cbf"
    with _registered(METRICS, cls):
        for data, where in ((plain, ""), (guarded, " (behind the safety filter, sensing imperfect)")):
            _metric_runs(check, cls, data, keys, x, v, where)


def _metric_runs(check: _Check, cls, data: dict, keys, x, v, where: str) -> None:
    """check_metric's runs of one scenario (``where``: how it differs from the plain one, for messages)."""

    check = _Suffixed(check, where)
    scn = _load(check, "the check's scenario", data)
    whole = _simulate(check, "a run recorded whole", scn)[0]
    every = summary(whole).to_dict()  # columns may read other metrics' keys (a run's duration)
    values = _values(check, "over the whole record", every, keys)
    for key in keys:
        _typed(check, cls, key, values[key])
    cols = check.call("columns(values) (the run's summary)", cls.columns, every)
    check.that(isinstance(cols, dict), "columns(values)", f"must return a dict, got {type(cols).__name__}")
    for key, value in cols.items():
        check.that(not isinstance(value, (list, dict, np.ndarray)), "columns(values)", f"{key} is not a scalar column")

    again = _values(check, "the same run again", summary(_simulate(check, "the same run again", scn)[0]), keys)
    _same(check, "the same run twice (determinism)", again, values)

    fresh = check.call("__init__(ctx)", cls, context_of_record(whole))
    record = Samples.of_record(whole)
    for i in range(record.S):
        check.call("update(samples), one sample at a time", fresh.update, _sample(record, i))
    one_by_one = _values(check, "fed one sample at a time", check.call("result(b, ids)", fresh.result, 0, None), keys)
    _same(check, "fed one sample at a time against fed the whole record", one_by_one, values)

    part = _load(check, "the scenario recorded in part", data, {"recording": {"every": 7, "agents": [0]}})
    online = _simulate(check, "a run recorded in part (metrics on the fly)", part)[0]
    _same(
        check,
        "on the fly (a run recorded in part) against the whole record",
        _values(check, "on the fly", summary(online), keys),
        values,
    )

    batch = _simulate(check, "two swarms in one batch (metrics on the fly)", scn, x, v, fields=())
    for b in range(2):
        alone_scn = _load(
            check, f"swarm {b} alone", data, {"swarm.positions": x[b].tolist(), "swarm.velocities": v[b].tolist()}
        )
        alone = _values(check, f"swarm {b} alone", summary(_simulate(check, f"swarm {b} alone", alone_scn)[0]), keys)
        got = _values(check, f"swarm {b} of a batch", summary(batch[b]), keys)
        _same(check, f"swarm {b} of a batch against it alone (swarms are independent)", got, alone)
