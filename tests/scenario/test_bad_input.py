"""Bad input: one line naming the field, exit code 2, no traceback, nothing on disk."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from swarmfield.cli import main

# (overrides, the field the message must name)
BAD_OVERRIDES = [
    (["swarm.formaton=3"], "swarm.formaton: unknown key"),
    (["controller.kk=3"], "controller.kk: unknown key"),
    (["dt=.nan"], "dt:"),
    (["controller.k=.nan"], "controller.k:"),
    (["swarm.mass=.nan"], "swarm.mass:"),
    (["targets.0.velocity=[.nan, 0]"], "targets[0].velocity:"),
    (["dt=0"], "dt:"),
    (["dt=-0.001"], "dt:"),
    (["duration=0"], "duration:"),
    (["swarm.mass=0"], "swarm.mass:"),
    (["swarm.mass=-1"], "swarm.mass:"),
    (["swarm.mass=[1, 1, 1]"], "swarm.mass: has 3 entries for 5 agents"),
    (["swarm.security_distance=0"], "swarm.security_distance:"),
    (["swarm.security_distance=-1"], "swarm.security_distance:"),
    (["swarm.obstacle_clearance=0"], "swarm.obstacle_clearance:"),
    (["swarm.max_acceleration=0"], "swarm.max_acceleration:"),
    (["swarm.formation.ring.radius=0"], "swarm.formation.ring.radius:"),
    (["swarm.formation.ring.count=0"], "swarm.formation.ring.count:"),
    (["swarm.formation.ring.count=2.5"], "swarm.formation.ring.count:"),
    (["controller.repulsive.type=magnetic"], "controller.repulsive.type: unknown potential type"),
    (["controller.repulsive.p=1.5"], "controller.repulsive.p:"),
    (["controller.repulsive.p=0"], "controller.repulsive.p:"),
    (["controller.repulsive.p=-2"], "controller.repulsive.p:"),
    (["controller.law=nope"], "controller.law: unknown law"),
    (["integrator=leapfrog"], "integrator: unknown integrator"),
    (["dt=10"], "dt: must not exceed duration"),
    (["targets.0.velocity=[1, 2, 3, 4]"], "targets[0].velocity: must be a list of 2 or 3 numbers"),
    (["targets.0.velocity=[1]"], "targets[0].velocity:"),
    (["targets=[]"], "targets:"),
    (["targets.0.after=1.0"], "targets[0].after:"),
    (["targets=[{velocity: [1, 0]}, {velocity: [0, 1], after: soon}]"], "targets[1].after:"),
    (["controller.sample_period=0.0015"], "controller.sample_period:"),
    (["swarm.positions=[[0, 0], [1, 1]]", "swarm.velocities=[[0, 0], [0, 0]]"], "swarm: give one of formation"),
    (["swarm.formation=null"], "swarm: give one of formation"),
    (
        ["swarm.formation=null", "swarm.positions=[]", "swarm.velocities=[]"],
        "swarm.positions: needs at least one agent",
    ),
    (
        ["swarm.formation=null", "swarm.positions=[[0, 0], [0, 0]]", "swarm.velocities=[[0, 0], [0, 0]]"],
        "swarm.positions: agents 0 and 1 coincide",
    ),
    (
        ["swarm.formation=null", "swarm.positions=[[0, 0], [3, 0]]", "swarm.velocities=[[0, 0]]"],
        "swarm.velocities: has 1 entries for 2 positions",
    ),
    (
        ["swarm.formation=null", "swarm.positions=[[0, 0, 0, 0]]", "swarm.velocities=[[0, 0]]"],
        "swarm.positions[0]: must be a list of 2 or 3 numbers",
    ),
    (["obstacles=[{position: [1]}]"], "obstacles[0].position:"),
    (["seed=-1"], "seed:"),
    (["noequals"], "--set: expected PATH=VALUE"),
    # issue 4: laws, their params, sensing, the safety filter, per-group targets
    (["controller.law=olfati_saber", "controller.params={foo: 1}"], "controller.params.foo: unknown key"),
    (["controller.law=olfati_saber", "controller.params={d: -1}"], "controller.params.d:"),
    (["controller.law=olfati_saber", "controller.params={epsilon: 1.5}"], "controller.params.epsilon:"),
    (["controller.law=olfati_saber", "controller.params={d: .nan}"], "controller.params.d:"),
    (
        ["controller.law=reynolds", "controller.params={separation: {weight: 1}}"],
        "controller.params.separation.radius:",
    ),
    (["controller.law=orca", "controller.params={tau: 0}"], "controller.params.tau:"),
    (["controller.params={d: 2}"], "controller.params: law 'thesis' takes no params"),
    (["controller.law=gradient_apf", "controller.params={k_r: 2}"], "controller.params.k_r: unknown key"),
    (["controller.neighbours=0"], "controller.neighbours:"),
    (["controller.neighbours=2.5"], "controller.neighbours:"),
    (["controller.neighbours=3"], "controller.neighbours: the thesis law"),
    (["controller.safety=magic"], "controller.safety:"),
    (["controller.cbf.rate=0"], "controller.cbf.rate:"),
    (["controller.cbf.rate=.nan"], "controller.cbf.rate:"),
    (["controller.cbf.share=1.5"], "controller.cbf.share:"),
    (["controller.cbf.share=0"], "controller.cbf.share:"),
    (["controller.cbf.margin=-1"], "controller.cbf.margin:"),
    (["controller.cbf.form=quadratic"], "controller.cbf.form:"),
    (["controller.cbf.fallback=pray"], "controller.cbf.fallback:"),
    (["controller.cbf.gain=1"], "controller.cbf.gain: unknown key"),
    (["controller.law=olfati_saber", "controller.engine=fused"], "controller.engine: fused needs"),
    (["controller.law=orca_pyrvo", "obstacles=[{position: [0, 0, 1]}]"], "obstacles: orca_pyrvo is 2-D"),
    (["targets=[{groups: [[1, 0]]}]"], "targets[0].groups: needs swarm.formation.groups"),
    (["targets=[{velocity: [1, 0], groups: [[1, 0]]}]"], "targets[0]: needs exactly one of velocity, groups"),
    (["targets=[{after: 1.0}]"], "targets[0]: needs exactly one of velocity, groups"),
]

BAD_HEAD_ON = [
    (["targets=[{groups: [[1, 0]]}]"], "targets[0].groups: has 1 velocities for 2 groups"),
    (["targets=[{groups: [[1, 0], [1, .nan]]}]"], "targets[0].groups[1]:"),
]


@pytest.mark.parametrize("overrides,expected", BAD_HEAD_ON, ids=[e for _, e in BAD_HEAD_ON])
def test_bad_group_targets(overrides, expected, capsys, tmp_path):
    argv = ["run", "head_on", "--out", str(tmp_path / "out")]
    for item in overrides:
        argv += ["--set", item]
    rc, out, err = _run(argv, capsys)
    assert rc == 2 and out == "" and err.count("\n") == 1 and expected in err, err
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(
    "argv,expected",
    [
        (["--laws", "boids"], "--laws: unknown law 'boids'"),
        (["--laws", "thesis"], "--laws: 'thesis': thesis needs a family"),
        (["--scenarios", "case9"], "--scenarios: unknown name 'case9'"),
        (["--safety", "maybe"], "--safety: unknown name"),
        (["--laws", "thesis:magnetic"], "--laws:"),
    ],
)
def test_bad_compare_input(argv, expected, capsys, tmp_path):
    rc, out, err = _run(["compare", *argv, "--out", str(tmp_path / "cmp")], capsys)
    assert rc == 2 and err.count("\n") == 1 and expected in err, err
    assert list(tmp_path.iterdir()) == []


def _run(argv, capsys):
    rc = main(argv)
    out = capsys.readouterr()
    return rc, out.out, out.err


@pytest.mark.parametrize("overrides,expected", BAD_OVERRIDES, ids=[e for _, e in BAD_OVERRIDES])
def test_bad_override_is_one_line_and_exit_2(overrides, expected, capsys, tmp_path):
    argv = ["run", "case1", "--out", str(tmp_path / "out")]
    for item in overrides:
        argv += ["--set", item]
    rc, out, err = _run(argv, capsys)
    assert rc == 2
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert expected in lines[0]
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()
    assert list(tmp_path.iterdir()) == []  # no staging folder left either


BAD_FILES = {
    "malformed YAML": ("name: x\nduration: [1, 2\n", "scenario: malformed YAML"),
    "not a mapping": ("- 1\n- 2\n", "scenario: the file must hold a mapping"),
    "missing key": ("duration: 1.0\ndt: 0.1\n", "swarm: required key is missing"),
    "unknown top-level key": ("durration: 1.0\n", "durration: unknown key"),
}


@pytest.mark.parametrize("name", list(BAD_FILES))
def test_bad_file(name, tmp_path, capsys):
    text, expected = BAD_FILES[name]
    path = tmp_path / "s.yaml"
    path.write_text(text)
    for command in (["run", str(path)], ["validate", str(path)], ["rmin", str(path), "--radii", "1:2:1"]):
        rc, out, err = _run(command, capsys)
        assert rc == 2
        assert err.count("\n") == 1 and expected in err, err


def test_missing_file(capsys):
    rc, _, err = _run(["run", "no/such/file.yaml"], capsys)
    assert rc == 2 and "scenario: no such file or built-in scenario" in err


@pytest.mark.parametrize(
    "radii,expected",
    [
        ("1:2", "--radii: expected START:STOP:STEP"),
        ("1:2:0", "STEP must be positive"),
        ("0:2:1", "START must be positive"),
        ("3:2:1", "STOP (2.0) must not be below START"),
        ("1:nan:1", "must be finite"),
        ("1:1e300:1e-300", "far more than the 10,000 radii"),  # once an OverflowError traceback
        ("1:2:1e-320", "far more than the 10,000 radii"),  # a subnormal step
        ("1:1.0000000000000002:1e-300", "far more than the 10,000 radii"),  # once a 300-digit count
        ("1:3:0.0001", "STEP 0.0001 gives far more than the 10,000 radii"),
    ],
)
def test_bad_radii(radii, expected, capsys):
    rc, _, err = _run(["rmin", "case1", "--radii", radii], capsys)
    assert rc == 2 and expected in err and err.count("\n") == 1


def test_rmin_needs_a_ring(capsys):
    rc, _, err = _run(["rmin", "obstacles", "--radii", "1:2:1"], capsys)
    assert rc == 2 and "swarm.formation: r_min needs a ring formation" in err


def test_usage_errors_are_one_line(capsys):
    for argv in (["run"], ["run", "case1", "--bogus"], ["rmin", "case1"], ["frobnicate"]):
        rc, _, err = _run(argv, capsys)
        assert rc == 2, argv
        assert err.count("\n") == 1, err


def test_out_that_is_a_file(tmp_path, capsys):
    f = tmp_path / "taken"
    f.write_text("keep me")
    rc, _, err = _run(["run", "case1", "--set", "duration=0.01", "--out", str(f)], capsys)
    assert rc == 2 and "--out:" in err
    assert f.read_text() == "keep me"


def test_console_script_exit_code(tmp_path):
    """The installed command itself exits 2 with one line and no traceback."""
    bad = tmp_path / "bad.yaml"
    bad.write_text(
        textwrap.dedent("""\
        duration: 1.0
        dt: 0.01
        swarm: {formation: {ring: {count: 0, radius: 8.0}}}
        controller: {k: 5}
        targets: [{velocity: [1, 0]}]
    """)
    )
    proc = subprocess.run([sys.executable, "-m", "swarmfield", "run", str(bad)], capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip() == (
        "swarmfield: error: swarm.formation.ring.count: Input should be greater than or equal to 1 (got 0)"
    )


def _fifo(tmp_path):
    path = tmp_path / "pipe.yaml"
    os.mkfifo(path)
    return path


@pytest.mark.parametrize(
    "make,kind",
    [
        (lambda tmp: Path("/dev/zero"), "is a character device"),
        (lambda tmp: tmp, "is a directory"),
        (_fifo, "is a FIFO (named pipe)"),
    ],
    ids=["device", "directory", "fifo"],
)
def test_validate_a_file_that_is_not_regular(make, kind, tmp_path):
    """/dev/zero, a folder or a FIFO: there, so never "no such file"; never read (a FIFO with no
    writer would block an open forever, /dev/zero a read): one line saying what it is, exit 2."""
    path = make(tmp_path)
    for command in ("validate", "run"):
        proc = subprocess.run(
            [sys.executable, "-m", "swarmfield", command, str(path)], capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2, proc.stderr
        assert proc.stderr.count("\n") == 1 and f"scenario: {str(path)!r} {kind}" in proc.stderr, proc.stderr
        assert "no such file" not in proc.stderr and "Traceback" not in proc.stderr
