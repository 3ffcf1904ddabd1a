"""A start read from a file (``swarm.start: FILE``): large swarms without large YAML.

Formats, by extension:

- ``.npz``: arrays ``positions`` and ``velocities``, each (N, 3) or (N, 2) (z = 0), m and m/s;
  ``velocities`` may be left out (all zero);
- ``.npy``: one (2, N, 3) or (2, N, 2) array, positions then velocities;
- ``.parquet``: columns ``x``, ``y`` (``z`` optional) and optionally ``vx``, ``vy``, ``vz``, one
  row per agent (the layout of a trajectory file's first sample).

A relative path is read from the scenario file's folder (from the current directory for a
built-in or a mapping). Every value must be finite and no two agents may coincide.
"""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import numpy as np

from swarmfield.errors import ScenarioError
from swarmfield.scenario.safe_yaml import not_regular

__all__ = ["read_start", "FIELD"]

FIELD = "swarm.start"

#: The most agents a start file may hold: 10^7 agents are 480 MB of positions and velocities, far
#: beyond what a run of them could step; a header claiming more is refused before it is allocated.
MAX_START_AGENTS = 10**7


def _checked_header(f, what: str, stored: int) -> tuple[int, ...]:
    """The shape a .npy header (at ``f``) claims, refused unless its data fits in ``stored`` bytes
    (what the file, or the zip member uncompressed, holds) and in :data:`MAX_START_AGENTS`.

    numpy allocates the claimed shape before it reads a byte of data: a 200-byte file claiming
    (2, 10^11, 3) was a 4 TiB MemoryError, a deflate bomb a bare MemoryError."""
    fmt = np.lib.format
    version = fmt.read_magic(f)
    if version == (1, 0):
        shape, _, dtype = fmt.read_array_header_1_0(f)
    elif version in ((2, 0), (3, 0)):
        shape, _, dtype = fmt.read_array_header_2_0(f)
    else:
        raise ValueError(f"unsupported .npy format version {version}")
    claimed = math.prod(shape) * dtype.itemsize
    if claimed > stored - f.tell():
        raise ScenarioError(
            FIELD, f"{what}'s header claims shape {shape} ({claimed} bytes) but the file holds {stored - f.tell()}"
        )
    agents = shape[1] if len(shape) == 3 else (shape[0] if shape else 0)
    if agents > MAX_START_AGENTS:
        raise ScenarioError(FIELD, f"{what} holds {agents} agents, more than {MAX_START_AGENTS}")
    return shape


def _check_npz(path: Path) -> None:
    with zipfile.ZipFile(path) as zf:
        for info in zf.infolist():
            name = info.filename.removesuffix(".npy")
            if name in ("positions", "velocities"):
                with zf.open(info) as f:
                    _checked_header(f, f"{str(path)!r} {name}", info.file_size)


#: numpy's kinds of a real number: signed and unsigned integers, floats. Complex (its imaginary part
#: would be dropped with a bare ComplexWarning), bool, object, datetime and strings are no positions.
_REAL_KINDS = "iuf"

_KIND_NAMES = {"c": "complex", "b": "bool", "O": "object", "M": "datetime", "m": "timedelta", "U": "text", "S": "bytes"}


def _real(a: np.ndarray, what: str) -> np.ndarray:
    """``a`` as float64, refused in one line unless it holds real numbers."""
    a = np.asarray(a)
    if a.dtype.kind not in _REAL_KINDS:
        kind = _KIND_NAMES.get(a.dtype.kind, str(a.dtype))
        raise ScenarioError(FIELD, f"{what} must be real numbers (integers or floats), got {kind} values ({a.dtype})")
    return a.astype(np.float64)


def _pad(a: np.ndarray, what: str) -> np.ndarray:
    a = _real(a, what)
    if a.ndim != 2 or a.shape[1] not in (2, 3):
        raise ScenarioError(FIELD, f"{what} must be (N, 2) or (N, 3), got shape {a.shape}")
    return np.concatenate([a, np.zeros((len(a), 3 - a.shape[1]))], axis=1) if a.shape[1] == 2 else a


def _columns(path: Path) -> tuple[np.ndarray, np.ndarray]:
    import pyarrow.parquet as pq  # lazy: only a start file reads parquet

    table = pq.read_table(path)
    names = set(table.column_names)
    if not {"x", "y"} <= names:
        raise ScenarioError(FIELD, f"{str(path)!r} needs columns x and y (and z, vx, vy, vz as it has them)")

    import pyarrow as pa

    def col(name):
        if name not in names:
            return np.zeros(table.num_rows)
        kind = table.schema.field(name).type
        if not (pa.types.is_integer(kind) or pa.types.is_floating(kind)):
            raise ScenarioError(
                FIELD, f"{str(path)!r} column {name!r} must be real numbers (integers or floats), got {kind} values"
            )
        return table.column(name).to_numpy().astype(np.float64)

    return np.stack([col("x"), col("y"), col("z")], 1), np.stack([col("vx"), col("vy"), col("vz")], 1)


def read_start(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """(positions, velocities), (N, 3) each, from a start file; :class:`ScenarioError` naming the problem."""
    path = Path(path)
    what = not_regular(path)
    if what is not None:  # a device (/dev/zero), a FIFO or a folder: there, but no start file
        raise ScenarioError(FIELD, f"{str(path)!r} is {what}, not a start file")
    if not path.is_file():
        raise ScenarioError(FIELD, f"no such file {str(path)!r}")
    suffix = path.suffix.lower()
    try:
        if suffix == ".npz":
            _check_npz(path)
            with np.load(path, allow_pickle=False) as data:
                if "positions" not in data:
                    raise ScenarioError(FIELD, f"{str(path)!r} holds no array 'positions'")
                x = _pad(data["positions"], f"{str(path)!r} positions")
                v = _pad(data["velocities"], f"{str(path)!r} velocities") if "velocities" in data else np.zeros_like(x)
        elif suffix == ".npy":
            with open(path, "rb") as f:
                _checked_header(f, repr(str(path)), path.stat().st_size)
            both = np.load(path, allow_pickle=False)
            if both.ndim != 3 or both.shape[0] != 2:
                raise ScenarioError(FIELD, f"a .npy start is (2, N, 3): positions then velocities; got {both.shape}")
            x, v = _pad(both[0], f"{str(path)!r} positions"), _pad(both[1], f"{str(path)!r} velocities")
        elif suffix == ".parquet":
            x, v = _columns(path)
        else:
            raise ScenarioError(FIELD, f"{str(path)!r}: a start file is .npz, .npy or .parquet")
    except ScenarioError:  # already one line naming the field: not wrapped again
        raise
    except (OSError, ValueError, zipfile.BadZipFile, EOFError) as exc:
        raise ScenarioError(FIELD, f"cannot read {str(path)!r}: {exc}") from None
    if len(x) == 0:
        raise ScenarioError(FIELD, "the file holds no agents")
    if x.shape != v.shape:
        raise ScenarioError(FIELD, f"{len(x)} positions but {len(v)} velocities")
    if not (np.isfinite(x).all() and np.isfinite(v).all()):
        raise ScenarioError(FIELD, "positions and velocities must be finite (no NaN or inf)")
    order = np.lexsort(x.T)
    same = np.flatnonzero((np.diff(x[order], axis=0) == 0).all(axis=1))
    if len(same):
        i, j = sorted((int(order[same[0]]), int(order[same[0] + 1])))
        raise ScenarioError(FIELD, f"agents {i} and {j} coincide at {x[i].tolist()}")
    return x, v
