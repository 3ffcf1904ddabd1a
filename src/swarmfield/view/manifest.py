"""The manifest of an output folder: which files a command wrote there, so that a rerun replaces
only its own earlier output and never a user's file named like one."""

from __future__ import annotations

import hashlib
import json
from fnmatch import fnmatchcase
from pathlib import Path, PurePosixPath

__all__ = [
    "MANIFEST",
    "MANIFEST_BYTES",
    "digest",
    "write_manifest",
    "read_manifest",
    "unlisted",
    "owned_names",
    "foreign_files",
]

MANIFEST = ".swarmfield-output.json"

#: The file in a ``DEST.partial-N`` folder that says which ``DEST`` it was kept beside: a later whole
#: output written to ``DEST`` removes the ``DEST.partial-N`` folders that carry it, and only those
#: (:func:`~swarmfield.view.output.remove_own_partials`); one without it (the user's, or renamed) is never touched.
PARTIAL_OF = ".swarmfield-partial-of"

#: A manifest lists a report folder's few dozen files; one far larger was not written by a command.
MANIFEST_BYTES = 4 << 20


def digest(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def write_manifest(stage: Path, mark: str, complete: bool = True) -> None:
    """Record in ``stage`` every regular file the command wrote there (not its staging marks), and
    whether the output is ``complete`` (an interrupted study's is not)."""
    files = {}
    for path in sorted(stage.rglob("*")):
        rel = path.relative_to(stage).as_posix()
        if rel in (".owner", ".partial", MANIFEST) or path.is_symlink() or not path.is_file():
            continue
        files[rel] = {"bytes": path.stat().st_size, "sha256": digest(path)}
    record = {"written_by": "swarmfield", "mark": mark, "complete": complete, "files": files}
    (stage / MANIFEST).write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")


def read_manifest(dest: Path, mark: str) -> dict | None:
    """The files ``dest``'s manifest lists (path -> size and hash), or None when it has no readable
    manifest of the command whose mark is ``mark`` (a folder written before manifests, or by hand)."""
    path = dest / MANIFEST
    try:
        if path.is_symlink() or not path.is_file() or path.stat().st_size > MANIFEST_BYTES:
            return None
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(record, dict) or record.get("mark") != mark or not isinstance(record.get("files"), dict):
        return None
    files = record["files"]
    return {k: v for k, v in files.items() if isinstance(v, dict)}


def unlisted(dest: Path, own: tuple[str, ...], listed: dict) -> list[str]:
    """What in ``dest`` is not the command's own: :func:`foreign_files`, and each file ``own`` names
    that the manifest does not list as it is (another size or content, a link, not listed at all)."""
    out = set(foreign_files(dest, own))
    for path in dest.rglob("*"):
        rel = path.relative_to(dest).as_posix()
        if rel in out or rel in (MANIFEST, PARTIAL_OF) or (not path.is_symlink() and path.is_dir()):
            continue
        entry = listed.get(rel)
        if (
            path.is_symlink()
            or entry is None
            or entry.get("bytes") != path.stat().st_size
            or entry.get("sha256") != digest(path)
        ):
            out.add(rel)
    return sorted(out)


def owned_names(own: str | tuple[str, ...] | None) -> tuple[str, ...]:
    return () if not own else ((own,) if isinstance(own, str) else tuple(own))


def foreign_files(dest: str | Path, own: str | tuple[str, ...]) -> list[str]:
    """The paths inside ``dest`` (relative, ``/``-separated, sorted) that none of the patterns of
    ``own`` names: what a command whose output is ``own`` did not write there.

    Each pattern is a relative path whose parts are shell patterns (``figures/*.png``); a path
    matches one of as many parts. A folder is named only when empty (``sub/``): one holding files
    is named by its files, the user's own. Links are not followed. The manifest (:data:`MANIFEST`)
    is never named.
    """
    dest = Path(dest)
    patterns = [PurePosixPath(p).parts for p in owned_names(own)]
    out = []
    for path in dest.rglob("*"):
        rel = path.relative_to(dest).parts
        if rel in ((MANIFEST,), (PARTIAL_OF,)):
            continue
        if any(len(p) == len(rel) and all(map(fnmatchcase, rel, p)) for p in patterns):
            continue
        if not path.is_symlink() and path.is_dir():
            if not any(path.iterdir()):
                out.append("/".join(rel) + "/")
            continue
        out.append("/".join(rel))
    return sorted(out)
