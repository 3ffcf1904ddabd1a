"""The ``--log`` of ``swarmfield fly``: every message sent and received, streamed to disk as the flight goes.

A flight's log is written while it flies, not kept until its end: every :data:`FLUSH_ROWS` rows
or :data:`FLUSH_SECONDS` s the rows so far go to a stream file beside the log,
``<log>.<random>.inflight.arrows`` (Apache Arrow's IPC stream format: a schema, then record
batches, each readable as soon as it is written). When the flight ends (to its end, interrupted,
or by an error in its loop) the stream becomes the Parquet file ``<log>`` at once (a rename), its
metadata saying whether the flight ran to its end (``swarmfield.complete``) and how it ended
(``swarmfield.outcome``), and the stream file is removed.

A process killed outright (SIGKILL, a power cut of the ground station) cannot do that last step:
its stream file stays, holding every batch written before the kill, all but the last
:data:`FLUSH_ROWS` rows or :data:`FLUSH_SECONDS` s. :func:`recover` reads it (a batch cut short
by the kill is left out) and writes the Parquet log, marked incomplete (``swarmfield.outcome``
``killed``); ``swarmfield recover-log STREAM`` does it from the command line. It refuses to
overwrite a log that exists (unless asked to) and refuses a stream with no row or that is no
flight's, in one line each.

Files are created new (``mkstemp``: nothing planted at their name is written through) with the
permissions of the user's umask, as every output file of swarmfield.
"""

from __future__ import annotations

import os
import stat
import time
from pathlib import Path

from swarmfield.errors import ScenarioError
from swarmfield.mavlink.reader import safe_json
from swarmfield.view.output import new_file_beside

__all__ = [
    "FlightLog",
    "recover",
    "read_batches",
    "FLUSH_ROWS",
    "FLUSH_SECONDS",
    "COLUMNS",
    "STREAM_SUFFIX",
]

#: Rows held in memory at most before they are written to the stream file.
FLUSH_ROWS = 2000
#: Seconds at most between two writes of the stream file.
FLUSH_SECONDS = 1.0
#: The log's columns: wall s since the log began, sent/received, agent (-1: none), system id (-1:
#: none), the message type, its fields as JSON, its raw frame as hex (received frames).
COLUMNS = ("wall_s", "direction", "agent", "sysid", "type", "fields", "raw")
#: How the stream file of a flight in progress (or killed) ends.
STREAM_SUFFIX = ".inflight.arrows"


def _schema():
    import pyarrow as pa

    return pa.schema([
        ("wall_s", pa.float64()), ("direction", pa.string()), ("agent", pa.int64()), ("sysid", pa.int64()),
        ("type", pa.string()), ("fields", pa.string()), ("raw", pa.string()),
    ])  # fmt: skip


def _to_parquet(batches, path: Path, complete: bool, outcome: str) -> None:
    """``batches`` as the Parquet log at ``path``, whole or not at all (a new file, then a rename that
    replaces ``path`` itself, never what a symlink at ``path`` points to)."""
    import pyarrow.parquet as pq

    meta = {b"swarmfield.complete": b"true" if complete else b"false", b"swarmfield.outcome": outcome.encode()}
    schema = _schema().with_metadata(meta)
    fd, tmp = new_file_beside(path, ".part")
    try:
        with os.fdopen(fd, "wb") as f, pq.ParquetWriter(f, schema) as writer:
            for batch in batches:
                writer.write_batch(batch)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


def read_batches(stream: Path, strict: bool = False):
    """The whole record batches of a stream file, in order; one cut short (a killed writer's) ends them.

    ``strict``: a file that is no Arrow stream of the log's schema raises ScenarioError instead of
    yielding nothing.
    """
    import pyarrow as pa
    import pyarrow.ipc as ipc

    with pa.OSFile(str(stream), "rb") as f:
        try:
            reader = ipc.open_stream(f)
        except (pa.ArrowInvalid, OSError, EOFError):
            if strict:
                raise ScenarioError(
                    "STREAM", f"{stream} is not a flight's stream file (no Arrow stream in it)"
                ) from None
            return  # killed before its schema was whole: nothing to read
        if strict and not reader.schema.equals(_schema()):
            raise ScenarioError("STREAM", f"{stream} is an Arrow stream but not a flight log's (other columns)")
        while True:
            try:
                yield reader.read_next_batch()
            except StopIteration:
                return
            except (pa.ArrowInvalid, OSError, EOFError):
                return  # the batch the kill cut short


def check_output_file(path: Path, option: str, force: bool, probe: bool = True) -> None:
    """Refuse, naming ``option`` (ScenarioError, nothing left behind), an output file path that cannot
    be written: a folder, a device, FIFO or socket (whatever ``force``), a path that exists (a
    symlink too, which is replaced, never followed) unless ``force``, a parent that is not a
    folder, or (``probe``) a folder in which no file can be created (``/proc``, ``/sys``, read-only),
    found by creating a file of a unique name there and removing it. ``fly --log``, ``recover-log
    --log`` and ``sim-vehicle --final`` are checked so before anything runs."""
    path = Path(path)
    if path.is_dir():
        raise ScenarioError(option, f"{path} is a folder")
    try:
        mode = os.lstat(path).st_mode
    except OSError:
        mode = None
    if mode is not None and not (stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
        # a device, a FIFO or a socket is not a file to replace, --force or not: renaming the written
        # file over /dev/null once made every later write to it land in a file
        raise ScenarioError(option, f"{path} is not a regular file (a device, FIFO or socket): give a file's path")
    if os.path.lexists(path) and not force:  # a symlink too, dangling or not: it is replaced, never followed
        raise ScenarioError(option, f"{path} exists: give --force to overwrite it, or another {option}")
    if not path.parent.is_dir():
        raise ScenarioError(option, f"{path.parent} is not a folder")
    if probe:
        try:
            fd, name = new_file_beside(path, ".probe")
            os.close(fd)
            os.unlink(name)
        except OSError as err:
            raise ScenarioError(option, f"cannot write a file in {path.parent} ({err.strerror or err})") from None


def recover(stream: str | Path, path: str | Path | None = None, overwrite: bool = False) -> Path:
    """The Parquet log of a killed flight, from its stream file (module docstring); returns its path.

    ``path`` defaults to the stream file's name without its random part and suffix (the ``--log``
    the flight was given); the log is marked ``swarmfield.complete: false``, ``swarmfield.outcome:
    killed``. The stream file is left as it is. Refused (ScenarioError, nothing written): a
    ``path`` that exists unless ``overwrite`` or cannot be written (:func:`check_output_file`), a
    stream that is not a flight's, or one with no row.
    """
    stream = Path(stream)
    if not stream.is_file():
        raise ScenarioError("STREAM", f"{stream} is not a file")
    if path is None:
        stem = stream.name[: -len(STREAM_SUFFIX)] if stream.name.endswith(STREAM_SUFFIX) else stream.name
        path = stream.with_name(stem.rsplit(".", 1)[0])
    path = Path(path)
    if path.resolve() == stream.resolve():
        raise ScenarioError("--log", f"{path} is the stream file itself")
    check_output_file(path, "--log", overwrite)
    batches = [b for b in read_batches(stream, strict=True) if b.num_rows]
    if not batches:
        raise ScenarioError("STREAM", f"{stream} holds no rows (killed before its first write): nothing to recover")
    _to_parquet(batches, path, False, "killed")
    return path


class FlightLog:
    """Every message sent and received (module docstring).

    :meth:`open` starts the stream file beside the log; without it the rows are kept in memory
    until :meth:`write`. ``sent`` and ``received`` count the rows of each direction.
    """

    def __init__(self, flush_rows: int = FLUSH_ROWS, flush_seconds: float = FLUSH_SECONDS):
        self.rows: list[dict] = []  # not yet written to the stream
        self.t0 = time.monotonic()
        self.sent = self.received = 0
        self.flush_rows, self.flush_seconds = int(flush_rows), float(flush_seconds)
        self.stream: Path | None = None
        self._file = self._writer = None
        self._flushed = time.monotonic()

    def open(self, path: Path) -> None:
        """Start the stream file beside ``path``; an OSError where the folder cannot take it."""
        import pyarrow as pa

        fd, name = new_file_beside(path, STREAM_SUFFIX, hidden=False)
        self.stream = Path(name)
        self._file = os.fdopen(fd, "wb")
        self._writer = pa.ipc.new_stream(self._file, _schema())
        # The schema is on disk at once (an empty batch makes the writer put it there): a flight
        # killed before its first flush leaves a stream file that says what it is, never 0 bytes.
        self._writer.write_batch(pa.RecordBatch.from_pylist([], schema=_schema()))
        self._file.flush()
        # pyarrow's first batch from Python rows, and its first one written, take 0.6 s (their
        # code is loaded then): longer than a vehicle's offboard-loss timeout, so not mid-flight.
        row = {"wall_s": 0.0, "direction": "sent", "agent": 0, "sysid": 0, "type": "", "fields": "{}", "raw": ""}
        sink = pa.BufferOutputStream()
        with pa.ipc.new_stream(sink, _schema()) as warm:
            warm.write_batch(pa.RecordBatch.from_pylist([row], schema=_schema()))

    def add(self, direction: str, agent: int | None, sysid: int | None, msg_type: str, fields: dict, raw=b"") -> None:
        self.rows.append(
            {
                "wall_s": time.monotonic() - self.t0,
                "direction": direction,
                "agent": -1 if agent is None else agent,
                "sysid": -1 if sysid is None else sysid,
                "type": str(msg_type),
                "fields": safe_json(fields),
                "raw": bytes(raw).hex(),
            }
        )
        if direction == "sent":
            self.sent += 1
        else:
            self.received += 1
        if self._writer is not None and (
            len(self.rows) >= self.flush_rows or time.monotonic() - self._flushed >= self.flush_seconds
        ):
            self.flush()

    def flush(self) -> None:
        """The rows so far to the stream file (to the operating system: a killed process keeps them)."""
        import pyarrow as pa

        self._flushed = time.monotonic()
        if self._writer is None or not self.rows:
            return
        self._writer.write_batch(pa.RecordBatch.from_pylist(self.rows, schema=_schema()))
        self._file.flush()
        self.rows = []

    def _close_stream(self) -> None:
        if self._writer is not None:
            self._writer.close()
            self._file.close()
            self._writer = self._file = None

    def write(self, path: Path, complete: bool, outcome: str) -> None:
        """The Parquet log at ``path``, from the stream and the rows not yet in it; the stream file goes."""
        import pyarrow as pa

        rest = [pa.RecordBatch.from_pylist(self.rows, schema=_schema())] if self.rows else []
        if self.stream is None:
            _to_parquet(rest, path, complete, outcome)
            return
        self._close_stream()

        def batches():
            yield from (b for b in read_batches(self.stream) if b.num_rows)
            yield from rest

        _to_parquet(batches(), path, complete, outcome)
        self.rows = []
        self.discard()

    def discard(self) -> None:
        """No log (nothing was sent): the stream file goes."""
        self._close_stream()
        if self.stream is not None:
            try:
                os.unlink(self.stream)
            except OSError:
                pass
            self.stream = None
