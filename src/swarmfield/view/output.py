"""Writing a run's files: all into a staging folder, then moved into place.

Nothing half-written is ever left at the destination: a failure while
writing removes the staging folder and leaves the destination as it was; an
interrupted stream is kept, marked partial; a killed run's staging folder is
removed by the next run into the same place (or ``swarmfield clean``).
"""

from __future__ import annotations

import functools
import inspect
import json
import os
import re
import shutil
import tempfile
from contextlib import contextmanager, suppress
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from swarmfield.errors import Interrupted, ScenarioError
from swarmfield.metrics.summary import split_per_agent
from swarmfield.runtime import pid_alive
from swarmfield.scenario.load import scenario_to_yaml
from swarmfield.view import plots
from swarmfield.view.manifest import (
    MANIFEST,
    PARTIAL_OF,
    foreign_files,
    owned_names,
    read_manifest,
    unlisted,
    write_manifest,
)

__all__ = [
    "check_destination",
    "STUDY_RECORD",
    "make_folder",
    "output_lock",
    "locked_output",
    "keep_partial",
    "partial_destination",
    "remove_own_partials",
    "file_stem",
    "staged_directory",
    "stale_stages",
    "clean_stale",
    "write_run",
    "json_dumps",
    "new_file_beside",
    "user_umask",
    "FIGURE_ROWS",
]

#: Above this many recorded rows (samples x agents) ``--out`` draws no figures.
FIGURE_ROWS = 2_000_000


def json_dumps(obj) -> str:
    """JSON with NaN/inf refused (they are not JSON); indented unless it holds long per-agent lists."""
    long = isinstance(obj, dict) and any(isinstance(v, list) and len(v) > 1000 for v in obj.values())
    return json.dumps(obj, indent=None if long else 2, allow_nan=False)


#: Characters a file name made from a name in a user's file keeps (others become ``_``).
_UNSAFE = re.compile(r"[^A-Za-z0-9_.-]+")


def file_stem(name, fallback: str = "swarm", limit: int = 100) -> str:
    """``name`` (a scenario's or a study's) as one plain file-name component for a folder the
    command line chose: runs of characters other than letters, digits, ``_ . -`` become ``_``,
    no leading or trailing dot (``../x`` is ``x``, ``/etc/passwd`` is ``etc_passwd``), at most
    ``limit`` characters; ``fallback`` where nothing is left. A name never chooses the folder."""
    stem = _UNSAFE.sub("_", str(name))[:limit].strip("._-")
    return stem or fallback


STAGE_TAG = ".swarmfield-stage-"


def _stage_prefix(dest: Path) -> str:
    return f".{dest.name}{STAGE_TAG}"


def stale_stages(dest: str | Path) -> list[Path]:
    """Staging folders of ``dest`` left by a run that died (SIGKILL, power loss): its writer is gone.

    Each staging folder holds an ``.owner`` file with the writer's process id; a folder whose
    writer no longer runs is stale, and so is one that lost its owner file as it was being committed
    (it holds the output's manifest, :data:`~swarmfield.view.manifest.MANIFEST`). Names decide
    nothing: a folder of that name with neither mark, a link or a file is not a stage, and stays.
    """
    dest = Path(dest)
    parent = dest.absolute().parent
    if not parent.is_dir():
        return []
    stale = []
    for stage in parent.glob(_stage_prefix(dest) + "*"):
        if stage.is_symlink() or not stage.is_dir():
            continue
        owner = stage / ".owner"
        if owner.is_file() and not owner.is_symlink():
            try:
                pid = int(owner.read_text().split()[0])
            except (OSError, ValueError, IndexError):
                continue  # a stage being made: its writer writes its pid next
            if not pid_alive(pid):
                stale.append(stage)
        elif (stage / MANIFEST).is_file() and not (stage / MANIFEST).is_symlink():
            stale.append(stage)
    return sorted(stale)


def clean_stale(dest: str | Path) -> list[Path]:
    """Remove the stale staging folders of ``dest`` (:func:`stale_stages`); return what was removed."""
    removed = []
    for stage in stale_stages(dest):
        try:
            shutil.rmtree(stage)
        except OSError:  # another user's, or read-only: not said to be removed
            continue
        removed.append(stage)
    lock = Path(dest).absolute().parent / f".{Path(dest).name}{LOCK_TAG}"
    if fcntl is not None and lock.is_file() and not lock.is_symlink() and lock.resolve() not in _HELD:
        try:  # a killed writer's lock file, which nobody holds now
            fd = os.open(lock, os.O_RDWR)
        except OSError:
            return removed
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            os.unlink(lock)
            removed.append(lock)
        except OSError:  # held by a live writer: its lock stays
            pass
        finally:
            os.close(fd)
    return removed


#: The file that marks a study's record (a sweep's, resumable): ``--force`` of any other command
#: does not replace a folder holding one (a sweep's or a tune's own --force clears its own files only).
STUDY_RECORD = "_study.json"


#: The record a command that replaces its own earlier output (``own``) writes into its folder: the
#: files it wrote, with their sizes and SHA-256. Only a file listed there, unchanged, is its own: a
#: user's file named like one (a ``degrade.md`` of their own, a ``figures/my_plot.png``) is not.
def check_destination(
    dest: str | Path, force: bool = False, own: str | tuple[str, ...] | None = None, study: bool = False
) -> None:
    """Refuse, in one line, a destination a run must not write into (call it before long work too).

    The current directory or one above it, a root, a file, or a non-empty folder without
    ``force``. ``own``: what the command writes, as patterns of :func:`foreign_files`, the first
    the file that marks its output (a study's ``report.md``). A folder whose manifest
    (:data:`MANIFEST`, written by :func:`staged_directory`) is that command's, and which holds only
    files the manifest lists, unchanged, is an earlier output of the same command, replaced without
    ``force``. A folder with anything else in it (a file the manifest does not list, one edited
    since) is refused without ``force``, naming what; one without a manifest (written by hand, or
    before manifests) is refused as not empty. The command never removes what it did not write
    unless told to, and never a study's record (:data:`STUDY_RECORD`) unless it is that study's
    command (``study``).
    """
    dest = Path(dest)
    if str(dest) in ("", "."):
        raise ScenarioError("--out", "must name a folder of its own, not the current directory")
    resolved = dest.resolve()
    if resolved == Path.cwd().resolve() or resolved in Path.cwd().resolve().parents or resolved.parent == resolved:
        raise ScenarioError("--out", f"{str(dest)!r} is the current directory, one above it, or a root: name a folder")
    if dest.exists() and not dest.is_dir():
        raise ScenarioError("--out", f"{str(dest)!r} exists and is not a directory")
    if force and not study and (dest / STUDY_RECORD).is_file():
        raise ScenarioError(
            "--out",
            f"{str(dest)!r} holds a study's record ({STUDY_RECORD}): --force does not replace a study; "
            "choose another folder, or remove it yourself",
        )
    if force or not dest.is_dir() or not any(dest.iterdir()):
        return
    own = owned_names(own)
    if not own:
        raise ScenarioError("--out", f"{str(dest)!r} exists and is not empty: pass --force to replace it")
    try:
        listed = read_manifest(dest, own[0])
        foreign = foreign_files(dest, ()) if listed is None else unlisted(dest, own, listed)
    except OSError as exc:
        raise ScenarioError("--out", f"cannot read {str(dest)!r}: {exc.strerror or exc}") from None
    shown = ", ".join(foreign[:3]) + (f" and {len(foreign) - 3} more" if len(foreign) > 3 else "")
    if listed is None:  # written by hand, by another command, or before manifests: nothing in it is ours
        raise ScenarioError(
            "--out",
            f"{str(dest)!r} exists and is not empty, and no {MANIFEST} in it says this command wrote "
            f"it ({shown}): pass --force to replace it",
        )
    if foreign:
        raise ScenarioError(
            "--out",
            f"{str(dest)!r} holds files this command did not write, or changed since ({shown}): "
            "pass --force to replace the folder whole, or name another folder",
        )


try:
    import fcntl
except ImportError:  # pragma: no cover - not POSIX: no lock (one writer is then the user's to ensure)
    fcntl = None

#: The lock files held by this process (path -> depth): a command holds its folder's lock for its
#: whole work and :func:`staged_directory` takes it again; ``flock`` is per open file, so a second
#: open in the same process would refuse the process itself.
_HELD: dict[Path, int] = {}

LOCK_TAG = ".swarmfield-lock"


def _holder(text: str) -> str:
    """Who holds a lock, from its file's ``pid N COMMAND`` line: ``"a sweep (pid N)"``."""
    words = text.split()
    if len(words) >= 3 and words[0] == "pid" and words[1].isdigit():
        return f"a {words[2]} (pid {words[1]})"
    if len(words) == 2 and words[0] == "pid" and words[1].isdigit():
        return f"another command (pid {words[1]})"
    return "another command"


@contextmanager
def output_lock(dest: str | Path, what: str = "command"):
    """Hold the lock of output folder ``dest`` (a file ``.NAME.swarmfield-lock`` beside it: the
    folder itself is replaced by a rename, which a lock inside it would not survive). Every command
    that writes an output folder takes this one lock (run, compare, degrade, reproduce, sweep, tune,
    plot's figures), so any second writer of the same folder is refused at once, in one line
    (:class:`ScenarioError` on ``--out``, exit 2) naming the holder's command and pid, as the lock
    file records them (``pid N COMMAND``). The lock is the open file's: a writer killed by SIGKILL
    releases it, and the file left behind locks nothing."""
    dest = Path(dest)
    parent = dest.absolute().parent
    path = (parent / f".{dest.name}{LOCK_TAG}").resolve() if parent.is_dir() else parent / f".{dest.name}{LOCK_TAG}"
    if path in _HELD:
        _HELD[path] += 1
        try:
            yield
        finally:
            _HELD[path] -= 1
        return
    while True:
        try:
            parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise ScenarioError("--out", f"cannot write to {str(parent)!r}: {exc.strerror or exc}") from None
        if fcntl is None:
            break
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = _holder(os.pread(fd, 128, 0).decode(errors="replace"))
            os.close(fd)
            raise ScenarioError(
                "--out",
                f"{str(dest)!r} is being written by {holder}; wait for it to finish (then run the same "
                "command again to go on), or give another folder",
            ) from None
        try:  # the holder before us removes the file as it lets go: lock the file that is there now
            if os.stat(path).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"pid {os.getpid()} {what}\n".encode(), 0)
        _HELD[path] = 1
        try:
            yield
        finally:
            del _HELD[path]
            with suppress(OSError):  # nothing is left beside the folder (a SIGKILL leaves a file that locks nothing)
                os.unlink(path)
    finally:
        os.close(fd)  # releases the lock


def make_folder(folder: str | Path) -> None:
    """Make output folder ``folder`` (a study writes in place, under its :func:`output_lock`); a
    read-only folder or disk is one :class:`ScenarioError` on ``--out``."""
    try:
        Path(folder).mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise ScenarioError("--out", f"cannot write in {folder}: {exc.strerror or exc}") from None


def locked_output(what: str, arg: str = "out"):
    """Decorate a command whose parameter ``arg`` is its output folder: it holds that folder's
    :func:`output_lock` for its whole work, so a second one on the same folder is refused before it
    runs anything (and not after, when the first's output would be replaced)."""

    def wrap(fn):
        sig = inspect.signature(fn)

        @functools.wraps(fn)
        def locked(*args, **kwargs):
            bound = sig.bind(*args, **kwargs)
            bound.apply_defaults()
            with output_lock(bound.arguments[arg], what):
                return fn(*args, **kwargs)

        return locked

    return wrap


def _earlier_partial(dest: Path) -> bool:
    """Whether ``dest``'s manifest says it holds an interrupted (partial) output."""
    try:
        record = json.loads((dest / MANIFEST).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return isinstance(record, dict) and record.get("complete") is False


def mark_partial(target: Path, dest: Path) -> None:
    """Mark ``target``, a partial output kept beside ``dest``, as this command's own (:data:`PARTIAL_OF`)."""
    with suppress(OSError):  # without the mark the folder is only never removed: the safe side
        (target / PARTIAL_OF).write_text(f"{Path(dest).name}\n", encoding="utf-8")


def remove_own_partials(dest: str | Path) -> list[Path]:
    """Remove the ``DEST.partial-N`` folders beside ``dest`` that an interrupted rerun of the command
    kept (they carry :data:`PARTIAL_OF` naming ``dest``), once a whole output is in ``dest``: they are
    stale. Folders without that mark, links and files are left alone. Returns those removed."""
    dest = Path(dest)
    removed = []
    for beside in sorted(dest.absolute().parent.glob(f"{_glob_escape(dest.name)}.partial-*")):
        if not re.fullmatch(r"\d+", beside.name[len(dest.name) + len(".partial-") :]):
            continue
        if beside.is_symlink() or not beside.is_dir():
            continue
        try:
            mark = (beside / PARTIAL_OF).read_text(encoding="utf-8").strip()
        except (OSError, UnicodeDecodeError):
            continue
        if mark != dest.name:
            continue
        shutil.rmtree(beside, ignore_errors=True)
        removed.append(beside)
    return removed


def _glob_escape(name: str) -> str:
    return re.sub(r"([*?\[])", r"[\1]", name)


def partial_destination(dest: str | Path) -> Path:
    """Where an interrupted command's partial output goes: ``dest`` when it is missing, empty, or
    holds an earlier partial output (its manifest says so); otherwise the first free
    ``DEST.partial-N`` beside it, so that an interrupted rerun never replaces a complete output."""
    dest = Path(dest)
    if not dest.exists() or (dest.is_dir() and not dest.is_symlink() and not any(dest.iterdir())):
        return dest
    if dest.is_dir() and not dest.is_symlink() and _earlier_partial(dest):
        return dest
    n = 1
    while True:
        beside = dest.with_name(f"{dest.name}.partial-{n}")
        if not beside.exists() and not beside.is_symlink():
            return beside
        n += 1


def keep_partial(
    exc: BaseException, out: str | Path, done: int, total: int, units: str, whole: str, page: str, write
) -> Interrupted:
    """The stop of a study interrupted after ``done`` of its ``total`` ``units`` (``cells``, ``runs``),
    which writes its rows only at the end: the finished ones written by ``write(target, note)`` to
    where :func:`partial_destination` says (never over an earlier complete output), ``note`` the
    page's first paragraph, and the line that says where they are and how to go on (``whole``: what
    a rerun gives, ``page``: the page that says partial)."""
    stop = Interrupted(getattr(exc, "signum", 2), kept=None)
    if not done:
        stop.resume = f"no {units[:-1]} had finished, nothing was written; run the same command again"
        return stop
    target = partial_destination(out)
    write(
        target,
        f"**Partial: interrupted after {done} of {total} {units}.** The rows below are whole runs; "
        f"run the same command again for {whole} (it writes the whole one to its --out).",
    )
    if target != Path(out):
        mark_partial(target, Path(out))
    stop.kept = str(target)
    stop.resume = (
        f"the {done} finished {units} of {total} are kept in {target} ({page} says partial)"
        + (
            ""
            if target == Path(out)
            else f"; {out} keeps its earlier output, untouched, and its next whole output removes {target}"
        )
        + f"; run the same command again for {whole} in {out}"
    )
    return stop


def user_umask() -> int:
    """The process's umask (read by setting it and putting it back)."""
    mask = os.umask(0)
    os.umask(mask)
    return mask


def new_file_beside(path: Path, suffix: str, hidden: bool = True) -> tuple[int, str]:
    """A new file of a unique name in ``path``'s folder (open descriptor, name), with the permissions
    the user's umask gives a new file: ``mkstemp`` creates it exclusively (a symlink planted at its
    name is never written through) but with mode 0600, which is for secrets, not an output."""
    fd, name = tempfile.mkstemp(prefix=f"{'.' if hidden else ''}{path.name}.", suffix=suffix, dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~user_umask())
    except BaseException:
        os.close(fd)
        os.unlink(name)
        raise
    return fd, name


@contextmanager
def staged_directory(
    dest: str | Path, force: bool = False, own: str | tuple[str, ...] | None = None, partial: bool = False
):
    """Yield a fresh staging folder beside ``dest``; on success it becomes ``dest``, at once.

    ``dest`` must not exist, or be empty, or (``force``) is replaced as a whole: the new folder is
    written beside it and renamed into place, and the old one removed after, so ``dest`` never
    mixes two runs. ``own``: what the command writes, its first entry the file that marks ``dest``
    as its earlier output (a study's ``report.md``); with it the finished folder gets a manifest of
    what the block wrote (:data:`MANIFEST`), and such a folder holding nothing else is replaced
    without ``force`` (:func:`check_destination`). Stale staging folders of ``dest`` (a killed run's) are removed first. A write
    failure (a full disk, a read-only folder) is one :class:`ScenarioError` and leaves no staging
    folder. A :class:`KeyboardInterrupt` (SIGINT, or SIGTERM through the CLI) inside the block is
    re-raised after the staging folder is moved into place if the block marked it ``partial``
    (a file ``.partial`` in it), and removed otherwise. Such a partial folder never replaces an
    earlier output: where ``dest`` holds one it goes to :func:`partial_destination` beside it, and
    the interrupt's ``kept`` and ``resume`` say so. ``partial``: the block writes an interrupted
    command's output (its manifest says ``"complete": false``). The folder's lock
    (:func:`output_lock`) is held throughout.
    """
    dest = Path(dest)
    with output_lock(dest):
        with _staged(dest, force, own, partial) as stage:
            yield stage


@contextmanager
def _staged(dest: Path, force: bool, own, partial: bool):
    check_destination(dest, force, own)
    parent = dest.absolute().parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        clean_stale(dest)
        stage = Path(tempfile.mkdtemp(prefix=_stage_prefix(dest), dir=parent))
        os.chmod(stage, 0o777 & ~user_umask())  # mkdtemp's 0700 is for secrets, not a run's results
        (stage / ".owner").write_text(f"{os.getpid()}\n")
    except OSError as exc:
        raise ScenarioError("--out", f"cannot write to {str(parent)!r}: {exc.strerror or exc}") from None
    own = owned_names(own)
    try:
        yield stage
        if own:
            write_manifest(stage, own[0], complete=not partial)
        _commit(stage, dest)
        if not partial:  # a whole output now: what interrupted reruns kept beside it is stale
            remove_own_partials(dest)
    except KeyboardInterrupt as exc:
        if (stage / ".partial").exists():
            (stage / ".partial").unlink()
            if own:
                write_manifest(stage, own[0], complete=False)
            target = partial_destination(dest)
            if target != dest:
                mark_partial(stage, dest)
            with output_lock(target):
                _commit(stage, target)
            if target != dest:  # the earlier output stays whole; say where the partial one went
                _kept_beside(exc, dest, target)
        raise
    except OSError as exc:
        name = getattr(exc, "filename", None) or dest
        raise ScenarioError("--out", f"cannot write {str(name)!r}: {exc.strerror or exc}") from None
    finally:
        if stage.exists():
            shutil.rmtree(stage, ignore_errors=True)


def _kept_beside(exc: BaseException, dest: Path, target: Path) -> None:
    """Tell an interrupt that its partial output is in ``target``, ``dest`` untouched."""
    try:
        exc.kept = str(target)
        exc.resume = (
            f"{dest} keeps its earlier output, untouched; what this run finished is kept beside it in "
            f"{target}; run the same command again to replace {dest} with a whole output (which also "
            f"removes {target})"
        )
    except AttributeError:  # pragma: no cover - a KeyboardInterrupt always takes attributes
        pass


def _commit(stage: Path, dest: Path) -> None:
    """Put ``stage`` in the place of ``dest``: one rename, or two around a replaced folder."""
    (stage / ".owner").unlink(missing_ok=True)
    if not dest.exists() or (dest.is_dir() and not any(dest.iterdir())):
        os.replace(stage, dest)  # onto nothing, or an empty folder: atomic
        return
    old = Path(tempfile.mkdtemp(prefix=f".{dest.name}.old-", dir=stage.parent))
    os.replace(dest, old / dest.name)
    os.replace(stage, dest)
    shutil.rmtree(old, ignore_errors=True)


def write_metrics(stage: Path, values: dict, complete: bool = True) -> None:
    """``metrics.json`` (``complete`` and the run's scalars) and ``agents.parquet`` (one row per agent:
    ``agent``, 0-based, and each per-agent metric), so that a 10^6-agent run's JSON stays small."""
    scalars, per_agent = split_per_agent(values)
    (stage / "metrics.json").write_text(json_dumps({"complete": complete, **scalars}) + "\n")
    if per_agent:
        n = len(next(iter(per_agent.values())))
        columns = {"agent": pa.array(np.arange(n, dtype=np.int32))}
        columns.update({k: pa.array(v) for k, v in per_agent.items()})
        pq.write_table(pa.table(columns), stage / "agents.parquet")


def write_run(result, summary, dest: str | Path, force: bool = False) -> list[str]:
    """Write ``trajectory.parquet``, ``metrics.json``, ``scenario.yaml`` and figures to ``dest``.

    Returns the names written. ``force``: replace a non-empty ``dest`` (see :func:`staged_directory`).
    """

    with staged_directory(dest, force) as stage:
        result.write_parquet(stage / "trajectory.parquet")
        write_metrics(stage, summary.to_dict())
        (stage / "scenario.yaml").write_text(scenario_to_yaml(result.scenario))
        for name, fig in plots.standard_figures(result, result.scenario.name).items():
            plots.save(fig, stage / f"{name}.png")
        names = sorted(p.name for p in stage.iterdir() if not p.name.startswith("."))
    return names
