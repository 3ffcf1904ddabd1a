"""Hostile scenario documents: alias bombs, huge files, duplicate keys, odd keys, YAML 1.2 numbers.

Each must end in one line naming the field and exit code 2 (or be read as a user means it), fast,
with nothing written; a hypothesis suite throws generated documents at ``validate``.
"""

from __future__ import annotations

import time

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from swarmfield.cli import main
from swarmfield.errors import ScenarioError
from swarmfield.scenario import safe_yaml
from swarmfield.scenario.load import load_scenario, parse_yaml
from swarmfield.scenario.safe_yaml import expanded_size, load_yaml


def billion_laughs(levels: int = 9) -> str:
    doc = 'a: &a ["lol","lol","lol","lol","lol","lol","lol","lol","lol"]\n'
    prev = "a"
    for name in "bcdefghijk"[: levels - 1]:
        doc += f"{name}: &{name} [" + ",".join([f"*{prev}"] * 9) + "]\n"
        prev = name
    return doc + f"name: *{prev}\n"


def _one_line(capsys, argv, field):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2, err
    assert len(err.strip().splitlines()) == 1 and field in err, err
    assert "Traceback" not in err
    return err


def test_an_alias_bomb_is_refused_at_once(tmp_path, capsys):
    path = tmp_path / "bomb.yaml"
    path.write_text(billion_laughs())
    start = time.perf_counter()
    err = _one_line(capsys, ["validate", str(path)], "scenario")
    assert "aliases" in err
    assert time.perf_counter() - start < 30  # it ran 268 s and died of MemoryError before (generous bound)


def test_the_expanded_size_is_counted_on_the_shared_graph():
    data = yaml.load(billion_laughs(9), Loader=safe_yaml.ScenarioLoader)  # noqa: S506
    assert expanded_size(data, limit=10**12) > 9**9
    # the mapping, "a", the list, 1, 2, the inner mapping, "b", 3: keys count as values
    assert expanded_size({"a": [1, 2, {"b": 3}]}) == 8
    loop: list = []
    loop.append(loop)
    assert expanded_size(loop) > safe_yaml.MAX_VALUES


def test_anchors_of_ordinary_size_still_work():
    text = load_yaml("base: &v [1, 2, 0]\nother: *v\n")
    assert text["other"] == [1, 2, 0]


def test_a_file_above_the_size_limit_is_refused_before_reading(tmp_path, capsys, monkeypatch):
    monkeypatch.setattr(safe_yaml, "MAX_FILE_BYTES", 1000)
    path = tmp_path / "big.yaml"
    path.write_text("name: x\n" + "# padding\n" * 200)
    err = _one_line(capsys, ["validate", str(path)], "scenario")
    assert "MiB" in err and "swarm.start" in err


def test_a_duplicate_key_is_an_error_with_its_lines(tmp_path, capsys):
    path = tmp_path / "dup.yaml"
    path.write_text(load_scenario_text() + "duration: 3\n")
    err = _one_line(capsys, ["validate", str(path)], "duration")
    assert "twice" in err and "lines" in err


def load_scenario_text() -> str:
    from swarmfield.scenario.load import builtin_text

    return builtin_text("case1")


def test_yaml_1_2_floats_are_numbers():
    assert load_yaml("a: 1e300\nb: 1e+3\nc: -2.5E-3\nd: .5\ne: 1_000\nf: '1e3'") == {
        "a": 1e300,
        "b": 1000.0,
        "c": -2.5e-3,
        "d": 0.5,
        "e": 1000,
        "f": "1e3",
    }
    assert load_scenario("case1", ["controller.k=1e1"]).controller.k == 10.0


def test_a_key_with_a_newline_gives_one_line(tmp_path, capsys):
    path = tmp_path / "nl.yaml"
    path.write_text('"bad\\nkey": 1\nname: x\n')
    err = _one_line(capsys, ["validate", str(path)], "scenario")
    assert "no name of the schema (not shown)" in err and "bad" not in err


def test_a_file_that_is_not_a_scenario_is_not_echoed_into_the_error(tmp_path, capsys):
    path = tmp_path / "shadow"
    path.write_text("root:*:20228:0:99999:7:::\ndaemon:*:20228:0:99999:7:::\n")  # as /etc/shadow is laid out
    err = _one_line(capsys, ["validate", str(path)], "scenario")
    assert "20228" not in err and "root" not in err
    err = _one_line(capsys, ["validate", "case1", "--set", "controller.max-gain=1"], "controller.max-gain")
    assert "unknown key" in err  # a key of a key's shape is named, to be corrected


def test_a_huge_value_is_not_printed_whole(capsys):
    err = _one_line(capsys, ["validate", "case1", "--set", "name=[" + ",".join(["1"] * 100000) + "]"], "name")
    assert len(err) < 500


def test_zero_is_said_once():
    with pytest.raises(ScenarioError) as err:
        load_scenario("case1", ["swarm.security_distance=0"])
    assert str(err.value).count("got") == 1


def test_deep_nesting_is_one_line(capsys):
    _one_line(capsys, ["validate", "case1", "--set", "name=" + "[" * 5000 + "]" * 5000], "name")


# --- generated documents -----------------------------------------------------------------------

_scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.text(max_size=12),
)
_values = st.recursive(
    _scalars,
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=8), inner, max_size=4),
    max_leaves=20,
)
_KEYS = [
    "name",
    "duration",
    "dt",
    "seed",
    "swarm",
    "controller",
    "targets",
    "obstacles",
    "faults",
    "sensing",
    "recording",
]


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(doc=st.dictionaries(st.sampled_from(_KEYS), _values, max_size=5), base=st.booleans())
def test_generated_documents_get_a_verdict_never_a_traceback(tmp_path_factory, capsys, doc, base):
    """Valid, or one line and exit 2: whatever the keys and values (mixed into case1, or alone)."""
    data = dict(parse_yaml(load_scenario_text())) if base else {}
    data.update(doc)
    folder = tmp_path_factory.mktemp("doc")
    path = folder / "s.yaml"
    path.write_text(yaml.safe_dump(data, allow_unicode=True))
    rc = main(["validate", str(path)])
    captured = capsys.readouterr()
    assert "Traceback" not in captured.err
    if rc == 0:
        assert "valid" in captured.out
    else:
        assert rc == 2, captured.err
        assert len(captured.err.strip().splitlines()) == 1, captured.err
    assert sorted(p.name for p in folder.iterdir()) == ["s.yaml"]  # validate writes nothing


@pytest.mark.parametrize("bound", ["10", "null"])
def test_huge_velocities_give_json_or_one_line(capfd, bound):
    """``velocities: +-1e300`` ended in 'Out of range float values are not JSON compliant'."""
    import json

    argv = [
        "run",
        "case1",
        "--json",
        "--set",
        "swarm.formation=null",
        "--set",
        "swarm.positions=[[0, 0, 0], [5, 0, 0]]",
        "--set",
        "swarm.velocities=[[1e300, 0, 0], [-1e300, 0, 0]]",
        "--set",
        f"swarm.max_acceleration={bound}",
        "--set",
        "duration=0.1",
    ]
    rc = main(argv)
    out, err = capfd.readouterr()
    if bound == "null":
        assert rc == 2 and out == "" and len(err.strip().splitlines()) == 1 and "infinite" in err
    else:
        assert rc == 0 and err == "", err  # no stray RuntimeWarning either
        assert json.loads(out)["min_distance"] == 5.0
