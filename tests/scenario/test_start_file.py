"""swarm.start: a start from .npz, .npy or .parquet flies exactly as the same start given in YAML."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
import yaml

from swarmfield.cli import main
from swarmfield.engine.run import simulate
from swarmfield.scenario.load import builtin_text, load_scenario

X = np.array([[0.0, 0.0, 0.0], [4.0, 1.0, 0.0], [-3.0, 5.0, 1.0], [2.0, -6.0, 0.0]])
V = np.array([[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.5, 0.5, 0.0], [0.0, 0.0, 0.2]])


def _scenario_file(tmp_path, start: str) -> str:
    data = yaml.safe_load(builtin_text("case1"))
    del data["swarm"]["formation"]
    data["swarm"]["start"] = start
    data["duration"] = 0.3
    path = tmp_path / "s.yaml"
    path.write_text(yaml.safe_dump(data))
    return str(path)


def _write(tmp_path, kind: str) -> str:
    if kind == "npz":
        np.savez(tmp_path / "start.npz", positions=X, velocities=V)
    elif kind == "npy":
        np.save(tmp_path / "start.npy", np.stack([X, V]))
    else:
        cols = dict(zip(["x", "y", "z", "vx", "vy", "vz"], np.concatenate([X, V], axis=1).T))
        pq.write_table(pa.table(cols), tmp_path / "start.parquet")
    return f"start.{kind}"


@pytest.mark.parametrize("kind", ["npz", "npy", "parquet"])
def test_a_start_file_flies_as_the_yaml_start(tmp_path, kind):
    scn = load_scenario(_scenario_file(tmp_path, _write(tmp_path, kind)))  # relative: beside the file
    assert scn.n_agents == 4
    listed = load_scenario(
        "case1",
        ["swarm.formation=null", f"swarm.positions={X.tolist()}", f"swarm.velocities={V.tolist()}", "duration=0.3"],
    )
    a, b = simulate(scn), simulate(listed)
    np.testing.assert_array_equal(a.positions, b.positions)
    np.testing.assert_array_equal(a.velocities, b.velocities)


def test_a_plane_start_and_no_velocities(tmp_path):
    np.savez(tmp_path / "flat.npz", positions=X[:, :2])
    scn = load_scenario(_scenario_file(tmp_path, "flat.npz"))
    res = simulate(scn)
    np.testing.assert_array_equal(res.positions[0], np.c_[X[:, :2], np.zeros(4)])
    np.testing.assert_array_equal(res.velocities[0], 0.0)


@pytest.mark.parametrize(
    "make, expected",
    [
        (lambda p: None, "no such file"),
        (lambda p: (p / "start.npz").mkdir(), "is a directory, not a start file"),
        (lambda p: np.savez(p / "start.npz", velocities=V), "no array 'positions'"),
        (lambda p: np.savez(p / "start.npz", positions=np.r_[X, X[:1]]), "coincide"),
        (lambda p: np.savez(p / "start.npz", positions=np.r_[X[:3], [[np.nan, 0, 0]]]), "finite"),
        (lambda p: np.savez(p / "start.npz", positions=X, velocities=V[:2]), "velocities"),
        (lambda p: (p / "start.npz").write_text("not a zip"), "cannot read"),
    ],
)
def test_a_bad_start_file_is_one_line(tmp_path, capsys, make, expected):
    make(tmp_path)
    assert main(["validate", _scenario_file(tmp_path, "start.npz")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "swarm.start" in err and expected in err, err


def test_start_and_a_formation_is_refused(capsys):
    assert main(["validate", "case1", "--set", "swarm.start=x.npz"]) == 2
    assert "give one of formation" in capsys.readouterr().err


def _lying_npy(f, shape, descr="<f8", data=b"") -> None:
    """A .npy header claiming ``shape``, followed by ``data`` (numpy allocates the claim first)."""
    np.lib.format.write_array_header_1_0(f, {"descr": descr, "fortran_order": False, "shape": shape})
    f.write(data)


def _lying_file(p):
    with open(p / "start.npy", "wb") as f:
        _lying_npy(f, (2, 10**11, 3), data=b"\0" * 96)


def _lying_member(p):
    import zipfile

    with zipfile.ZipFile(p / "start.npz", "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("positions.npy", "w") as f:
            _lying_npy(f, (10**11, 3), data=b"\0" * 48)


def _bomb(p):
    """60 MB of zeros deflated to kilobytes: 2 * 10^7 agents, over the bound, each byte present."""
    import zipfile

    with zipfile.ZipFile(p / "start.npz", "w", zipfile.ZIP_DEFLATED) as zf:
        with zf.open("positions.npy", "w", force_zip64=True) as f:
            _lying_npy(f, (2 * 10**7, 3), descr="|b1")
            chunk = b"\0" * (1 << 20)
            for _ in range(60 * 10**6 // len(chunk)):
                f.write(chunk)
            f.write(b"\0" * (60 * 10**6 % len(chunk)))


@pytest.mark.parametrize(
    "make, name, expected",
    [
        (_lying_file, "start.npy", "header claims shape (2, 100000000000, 3)"),
        (_lying_member, "start.npz", "positions's header claims shape (100000000000, 3)"),
        (_bomb, "start.npz", "20000000 agents, more than 10000000"),
    ],
)
@pytest.mark.parametrize("command", ["validate", "run"])
def test_a_start_file_whose_header_claims_too_much_is_one_line(
    tmp_path, capsys, monkeypatch, make, name, expected, command
):
    """A 200-byte .npy claiming (2, 10^11, 3) was numpy's 4 TiB MemoryError traceback, a deflate
    bomb a bare MemoryError: the header is read and checked against the bytes there and the bound
    on agents before anything is allocated."""
    monkeypatch.chdir(tmp_path)
    make(tmp_path)
    assert main([command, _scenario_file(tmp_path, name)]) == 2
    err = capsys.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "swarm.start" in err and expected in err and "Traceback" not in err, err
    assert sorted(q.name for q in tmp_path.iterdir()) == sorted(["s.yaml", name])


def _parquet(path, **over):
    cols = dict(zip(["x", "y", "z", "vx", "vy", "vz"], np.concatenate([X, V], axis=1).T))
    cols.update(over)
    pq.write_table(pa.table(cols), path)


@pytest.mark.parametrize(
    "name, make, kind",
    [
        ("start.npy", lambda p: np.save(p, np.stack([X, V]).astype(complex) + 1j), "complex"),
        ("start.npy", lambda p: np.save(p, np.stack([X, V]) > 0), "bool"),
        ("start.npz", lambda p: np.savez(p, positions=X.astype(np.complex64)), "complex"),
        ("start.npz", lambda p: np.savez(p, positions=X.astype("datetime64[s]")), "datetime"),
        ("start.npz", lambda p: np.savez(p, positions=X.astype(str)), "text"),
        ("start.parquet", lambda p: _parquet(p, x=[True, False, True, False]), "bool"),
        ("start.parquet", lambda p: _parquet(p, y=["a", "b", "c", "d"]), "string"),
    ],
    ids=["npy-complex", "npy-bool", "npz-complex", "npz-datetime", "npz-text", "parquet-bool", "parquet-text"],
)
def test_a_start_file_of_no_real_numbers_is_one_line_without_warnings(tmp_path, capfd, name, make, kind):
    import warnings

    make(tmp_path / name)
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a ComplexWarning (the imaginary part dropped) is a failure
        assert main(["validate", _scenario_file(tmp_path, name)]) == 2
    err = capfd.readouterr().err
    lines = err.strip().splitlines()
    assert len(lines) == 1 and "swarm.start" in err and "real numbers" in err and kind in err, err
    assert lines[0].count("swarm.start") == 1, err  # the field is named once, not as a repeated prefix


def test_a_start_file_of_another_shape_names_the_field_once(tmp_path, capsys):
    np.save(tmp_path / "start.npy", X)
    assert main(["validate", _scenario_file(tmp_path, "start.npy")]) == 2
    err = capsys.readouterr().err
    assert err.count("swarm.start") == 1 and "(2, N, 3)" in err and "cannot read" not in err, err
