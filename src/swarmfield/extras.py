"""The optional extras: which one provides a module, and the one line that says how to install it.

Every command and module that needs an optional package says so the same way: a
:class:`MissingExtra` (one line, exit code 2 from the command line) naming the package, its extra
and the install command, both for an install from the package index or a built wheel
(``pip install "swarmfield[zenoh]"``) and for a clone (``pip install ".[zenoh]"`` in its root: pip
reads ``swarmfield[...]`` as a name on the index, not as the folder it is run in).
"""

from __future__ import annotations

from importlib import import_module

from swarmfield.errors import SwarmfieldError

__all__ = ["EXTRAS", "MissingExtra", "install_hint", "require", "missing_extra"]

#: The top-level module an extra provides -> the extra's name in pyproject.toml.
EXTRAS = {
    "zenoh": "zenoh",
    "pymavlink": "mavlink",
    "rerun": "view",
    "gymnasium": "rl",
    "pettingzoo": "rl",
    "pyrvo": "orca",
    "dask": "studies",
    "distributed": "studies",
    "optuna": "studies",
    "cma": "studies",
    "rtamt": "studies",
    "pandas": "frames",
    "xarray": "frames",
    "rotorpy": "rotorpy",
}

#: The name on the package index where it is not the module's.
_PACKAGES = {"zenoh": "eclipse-zenoh", "rerun": "rerun-sdk"}


def install_hint(extra: str) -> str:
    """The install command for ``extra``, for a wheel or the index and for a clone."""
    return f'pip install "swarmfield[{extra}]" (in a clone\'s root: pip install ".[{extra}]")'


class MissingExtra(SwarmfieldError, ModuleNotFoundError):
    """An optional package that is not installed: what needs it, its extra and how to install it.

    A :class:`ModuleNotFoundError` too, so that code that falls back without the package still
    catches it; the command line prints it as one line, exit code 2.

    Parameters
    ----------
    module : the missing top-level module (``zenoh``).
    what : what needs it (``agents``, ``--view``, ``SimulationResult.to_pandas``).
    """

    def __init__(self, module: str, what: str | None = None):
        extra, package = EXTRAS.get(module), _PACKAGES.get(module, module)
        needs = f"{what} needs {package}" if what else f"{package} is not installed"
        text = f"{needs}, from the {extra} extra: {install_hint(extra)}" if extra else f"{needs}: pip install {package}"
        super().__init__(text, name=module)
        self.module, self.extra = module, extra


def missing_extra(exc: BaseException, what: str | None = None) -> MissingExtra | None:
    """The :class:`MissingExtra` for an import error of an extra's module, or None for any other error."""
    if isinstance(exc, MissingExtra):
        return exc
    name = getattr(exc, "name", None) if isinstance(exc, ModuleNotFoundError) else None
    root = (name or "").split(".")[0]
    return MissingExtra(root, what) if root in EXTRAS else None


def require(module: str, what: str):
    """Import ``module`` (an extra's), or raise :class:`MissingExtra` saying what needs it."""
    try:
        return import_module(module)
    except ModuleNotFoundError as exc:
        missing = missing_extra(exc, what)
        if missing is None:
            raise
        raise missing from None
