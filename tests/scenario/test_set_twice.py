"""``--set`` naming one key twice, in any spelling, is refused in one line naming both spellings
(a study file's duplicate key is refused too; the last silently winning hid a typo)."""

from __future__ import annotations

import shlex

import pytest

from swarmfield.cli import main
from swarmfield.scenario.load import load_scenario
from swarmfield.scenario.overrides import apply_overrides, as_set_option, set_option


@pytest.mark.parametrize(
    ("first", "second"),
    [
        ("duration=1", "duration=2"),
        ("targets.0.velocity=[1,0,0]", "targets.00.velocity=[2,0,0]"),
        ("targets.0.velocity=[1,0,0]", " targets.0.velocity=[2,0,0]"),
    ],
    ids=["same", "zero-padded", "spaced"],
)
@pytest.mark.parametrize("command", ["validate", "run"])
def test_a_key_set_twice_is_one_line_naming_both(tmp_path, capsys, first, second, command):
    argv = [command, "case1", "--set", first, "--set", second]
    if command == "run":
        argv += ["--out", str(tmp_path / "o"), "--quiet"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "Traceback" not in err[0], err
    assert "--set" in err[0] and repr(first.split("=")[0]) in err[0] and "give it once" in err[0], err[0]
    if first.split("=")[0] != second.split("=")[0].strip():
        assert repr(second.split("=")[0]) in err[0], err[0]
    assert not (tmp_path / "o").exists()


def test_two_keys_are_still_two(capsys):
    assert main(["validate", "case1", "--set", "duration=1", "--set", "dt=0.01"]) == 0


@pytest.mark.parametrize(
    "value",
    ["<script>x</script>", "it's a $(touch /tmp/x)", "a; rm -rf ~", "`id` | cat > f", "plain", "two words"],
)
def test_a_reported_set_option_is_read_back_by_a_shell_as_that_option_alone(value):
    option = as_set_option("description", value)
    words = shlex.split(option)
    assert words[0] == "--set" and len(words) == 2
    assert apply_overrides(load_scenario("case1").model_dump(mode="json"), [words[1]])["description"] == value
    assert shlex.split(set_option(f"description={value}")) == ["--set", f"description={value}"]


@pytest.mark.parametrize("order", [0, 1])
def test_a_set_holding_another_sets_key_is_refused_in_either_order(tmp_path, capsys, monkeypatch, order):
    monkeypatch.chdir(tmp_path)
    items = ["controller.k=1", "controller={k: 2, law: thesis, repulsive: {type: sinusoidal}}"]
    if order:
        items.reverse()
    argv = ["run", "case1", "--set", "duration=0.1", *(x for item in items for x in ("--set", item)), "--out", "ks"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "overlaps --set" in err[0] and "'controller' holds 'controller.k'" in err[0], err
    assert list(tmp_path.iterdir()) == []
