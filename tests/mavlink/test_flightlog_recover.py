"""Recovering a killed flight's log: refused on empty or foreign streams and over an existing log;
the stream file is never 0 bytes; ``swarmfield recover-log``."""

from __future__ import annotations

import pyarrow.parquet as pq
import pytest

pytest.importorskip("pyarrow")

from swarmfield.errors import ScenarioError  # noqa: E402
from swarmfield.mavlink.flightlog import FlightLog, recover  # noqa: E402


def _killed_stream(tmp_path, rows: int):
    """A flight's stream file as a kill leaves it (never closed), with ``rows`` rows flushed."""
    log = FlightLog()
    log.open(tmp_path / "fly-log.parquet")
    for k in range(rows):
        log.add("sent", 0, 1, "HEARTBEAT", {"k": k})
    log.flush()
    log._file.flush()
    return log, log.stream


def test_the_stream_file_holds_its_schema_from_the_start(tmp_path):
    log, stream = _killed_stream(tmp_path, 0)
    assert stream.stat().st_size > 0  # a kill before the first flush leaves a stream that says what it is
    with pytest.raises(ScenarioError, match="holds no rows"):
        recover(stream)
    assert not (tmp_path / "fly-log.parquet").exists()
    log.discard()


def test_recover_refuses_garbage_and_empty_files_and_an_existing_log(tmp_path):
    empty = tmp_path / "a.inflight.arrows"
    empty.write_bytes(b"")
    garbage = tmp_path / "b.inflight.arrows"
    garbage.write_bytes(b"\x00garbage" * 100)
    good = tmp_path / "good.parquet"
    good.write_bytes(b"PAR1 a good log")
    for bad in (empty, garbage):
        with pytest.raises(ScenarioError, match="not a flight's stream"):
            recover(bad, tmp_path / "out.parquet")
        assert not (tmp_path / "out.parquet").exists()
    log, stream = _killed_stream(tmp_path, 5)
    with pytest.raises(ScenarioError, match="exists: give --force"):
        recover(stream, good)
    assert good.read_bytes() == b"PAR1 a good log"
    out = recover(stream, good, overwrite=True)
    table = pq.read_table(out)
    assert table.num_rows == 5 and table.schema.metadata[b"swarmfield.outcome"] == b"killed"
    log.discard()


def test_recover_log_on_the_command_line(tmp_path, capsys):
    from swarmfield.cli import main

    log, stream = _killed_stream(tmp_path, 3)
    out = tmp_path / "rec.parquet"
    assert main(["recover-log", str(stream), "--log", str(out)]) == 0
    assert pq.read_table(out).num_rows == 3
    capsys.readouterr()
    assert main(["recover-log", str(stream), "--log", str(out)]) == 2  # exists: refused
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--force" in err[0], err
    empty = tmp_path / "e.inflight.arrows"
    empty.write_bytes(b"")
    assert main(["recover-log", str(empty), "--log", str(tmp_path / "x.parquet")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a flight's stream" in err[0] and not (tmp_path / "x.parquet").exists()
    log.discard()


@pytest.mark.parametrize("where", ["folder", "missing", "proc", "sys"])
def test_recover_log_refuses_a_log_it_cannot_write_in_one_line_as_fly_does(tmp_path, capsys, where):
    import os

    from swarmfield.cli import main

    if where in ("proc", "sys") and not os.path.isdir(f"/{where}"):
        pytest.skip(f"no /{where} here")
    folder = tmp_path / "adir.parquet"
    folder.mkdir()
    out = {"folder": folder, "missing": tmp_path / "nodir" / "x.parquet", "proc": "/proc/x.parquet",
           "sys": "/sys/x.parquet"}[where]  # fmt: skip
    log, stream = _killed_stream(tmp_path, 3)
    before = sorted(p.name for p in tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(["recover-log", str(stream), "--log", str(out), "--force"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--log" in err[0] and "Traceback" not in err[0], err
    assert sorted(p.name for p in tmp_path.rglob("*")) == before  # nothing written, not even a .part
    assert not any(folder.iterdir())
    log.discard()
