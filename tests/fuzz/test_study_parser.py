"""Fuzz: generated study documents through the study loader and planner.

Whatever the document (keys in odd spellings, axes of any kind with NaN, infinities, huge integers,
grid and log strings of any numbers, zips, sets, tune and falsify sections), :func:`load_study`
then :func:`plan_study` either give a checked plan or raise the project's one-line error
(:class:`~swarmfield.errors.ScenarioError`): never another exception. The example counts come
from the profile in conftest.py. Every failure found is kept as an explicit case
(tests/studies/test_hostile_studies.py holds those of the first runs).
"""

from __future__ import annotations

import math
import tempfile
from pathlib import Path

import yaml
from hypothesis import example, given
from hypothesis import strategies as st

from swarmfield.errors import ScenarioError
from swarmfield.studies.axes import MAX_AXIS_VALUES, axis_values
from swarmfield.studies.plan import plan_study
from swarmfield.studies.spec import Axis, load_study

KEYS = [
    "controller.k",
    "controller.repulsive.gain",
    "controller.repulsive.p",
    "swarm.formation.ring.radius",
    "swarm.formation.ring.speed",
    "targets.0.velocity",
    "targets.00.velocity",
    "targets.+0.velocity",
    "targets.0",
    "targets.1.velocity",
    "targets.\u0660.velocity",
    "targets.99999999999999999999.velocity",
    "duration",
    "seed",
    "controller..k",
    "",
    "controller.params.x",
    "no.such.key",
]

NUMBERS = st.one_of(
    st.integers(-5, 5),
    st.floats(-10, 10, allow_nan=False),
    st.sampled_from([0.0, -0.0, 1e-300, 1e-320, 1e300, 1.7e308, math.inf, -math.inf, math.nan, 10**23, -(2**63)]),
)
NUMBER_TEXT = st.one_of(
    NUMBERS.map(repr),
    st.sampled_from(["nan", "inf", "-inf", "1e400", "1_0", "0x10", " 1 ", "", "1" * 30, "٣"]),
    st.text(max_size=6),
)
RANGE_TEXT = st.tuples(NUMBER_TEXT, NUMBER_TEXT, NUMBER_TEXT).map(":".join) | st.text(max_size=12)

VALUE = st.recursive(
    NUMBERS | st.booleans() | st.none() | st.text(max_size=4),
    lambda inner: st.lists(inner, max_size=3) | st.dictionaries(st.text(max_size=3), inner, max_size=2),
    max_leaves=6,
)

AXIS = st.one_of(
    st.fixed_dictionaries({"grid": RANGE_TEXT}),
    st.fixed_dictionaries({"log": RANGE_TEXT}),
    st.fixed_dictionaries({"values": st.lists(VALUE, max_size=4)}),
    st.sampled_from(["uniform", "normal", "integers"]).flatmap(
        lambda kind: st.fixed_dictionaries(
            {kind: st.lists(NUMBERS, max_size=3)}, optional={"samples": st.integers(-1, 5) | st.just(10**9)}
        )
    ),
    st.dictionaries(st.sampled_from(["grid", "values", "log", "uniform", "samples", "bogus"]), VALUE, max_size=3),
)


@st.composite
def studies(draw) -> dict:
    doc: dict = {"scenario": draw(st.sampled_from(["case1", "case1", "nope", 3]))}
    keys = st.sampled_from(KEYS) | st.text(max_size=8)
    if draw(st.booleans()):
        doc["axes"] = draw(st.dictionaries(keys, AXIS, max_size=3))
    if draw(st.booleans()):
        doc["set"] = draw(st.dictionaries(keys, VALUE, max_size=2))
    if draw(st.booleans()):
        doc["seed"] = draw(st.integers(-1, 2**64))
    if draw(st.booleans()):
        doc["repeat"] = draw(st.integers(-1, 3) | st.just(10**20))
    if draw(st.booleans()) and doc.get("axes"):
        names = list(doc["axes"])
        doc["zip"] = draw(st.lists(st.lists(st.sampled_from(names + ["x"]), max_size=3), max_size=2))
    if draw(st.booleans()):
        param = st.one_of(
            st.fixed_dictionaries({"range": st.lists(NUMBERS, max_size=3)}, optional={"log": st.booleans()}),
            st.fixed_dictionaries({"choices": st.lists(VALUE, max_size=3)}),
        )
        doc["tune"] = {
            "parameters": draw(st.dictionaries(keys, param, max_size=2)),
            "objective": {"metric": draw(st.sampled_from(["convergence_time", "min_distance", "nope"]))},
            "constraints": draw(
                st.lists(
                    st.sampled_from(["min_distance >= security_distance", "min_distance >= 0\n", "x", "a >= nan"])
                    | st.text(max_size=20),
                    max_size=2,
                )
            ),
            "trials": draw(st.integers(-1, 3)),
        }
    if draw(st.booleans()):
        doc["falsify"] = {
            "space": draw(st.dictionaries(keys, st.lists(NUMBERS, max_size=3), max_size=2)),
            "budget": draw(st.integers(0, 8)),
        }
    if draw(st.booleans()):
        doc["perturb"] = {"position": {draw(st.sampled_from(["box", "ball"])): draw(NUMBERS)}}
    return doc


def _load_and_plan(text: str) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "study.yaml"
        path.write_text(text, encoding="utf-8")
        try:
            plan = plan_study(*load_study(path))
        except ScenarioError as exc:
            assert "\n" not in str(exc)
            return
    for point in plan.points:  # what a plan holds, every run can be named and written
        assert len(point.run) == 16


@given(studies())
@example({"scenario": "case1", "axes": {"controller.k": {"values": [math.nan]}}})
@example({"scenario": "case1", "axes": {"controller.k": {"grid": "0:1e300:1e-300"}}})
@example({"scenario": "case1", "axes": {"controller.k": {"integers": [1, 10**23], "samples": 2}}})
@example(
    {
        "scenario": "case1",
        "axes": {"targets.0.velocity": {"values": [[1, 0, 0]]}, "targets.00.velocity": {"values": [[2, 0, 0]]}},
    }
)
def test_a_generated_study_is_a_plan_or_one_line(doc):
    _load_and_plan(yaml.safe_dump(doc, allow_unicode=True))


@given(st.text(max_size=200))
def test_any_text_is_a_plan_or_one_line(text):
    _load_and_plan("scenario: case1\n" + text)


@given(st.sampled_from(["grid", "log"]), RANGE_TEXT)
@example("grid", "1:1e-320:-1e-320")
@example("grid", "0:100000000000000000000000000:1")
@example("log", "1e-300:1e300:100000")
def test_an_axis_string_is_values_or_one_line(kind, text):
    try:
        values = axis_values("controller.k", Axis(**{kind: text}), 0)
    except ScenarioError:
        return
    assert 1 <= len(values) <= MAX_AXIS_VALUES
    assert len(set(values)) == len(values)
    assert all(math.isfinite(v) for v in values)
