"""What every command shares: the app, the options used by several commands, the wrapper that
carries a Ctrl-C to :func:`~swarmfield.cli.main.main`, and small formatting helpers."""

from __future__ import annotations

import functools
from typing import Annotated

import typer

from swarmfield.errors import ScenarioError


def _version(value: bool) -> None:
    if value:
        from swarmfield.version import __version__  # lazy

        print(f"swarmfield {__version__}")
        raise typer.Exit()


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    help="Decentralized control of UAV swarms by artificial potential functions.",
)


class _Stopped(Exception):
    """A KeyboardInterrupt carried through typer, which would turn it into a bare exit code 130."""

    def __init__(self, interrupt: KeyboardInterrupt):
        super().__init__("interrupted")
        self.interrupt = interrupt


def _command(*args, **kwargs):
    """``app.command``, with Ctrl-C and SIGTERM reaching :func:`main` with how far the command got."""

    def register(fn):
        @functools.wraps(fn)
        def wrapper(*a, **k):
            try:
                return fn(*a, **k)
            except KeyboardInterrupt as exc:
                raise _Stopped(exc) from None

        return app.command(*args, **kwargs)(wrapper)

    return register


@app.callback()
def _options(
    version: Annotated[
        bool, typer.Option("--version", callback=_version, is_eager=True, help="Print the version and exit.")
    ] = False,
    threads: Annotated[
        int | None,
        typer.Option(
            "--threads",
            help="Threads for the compiled kernels (default: SWARMFIELD_THREADS, else every core).",
        ),
    ] = None,
) -> None:
    """Decentralized control of UAV swarms by artificial potential functions."""
    from swarmfield.runtime import set_threads, threads_from_environment  # lazy

    try:
        from_env = threads_from_environment()
        if threads is not None:
            set_threads(threads)
        elif from_env is not None:
            set_threads(from_env)
    except ValueError as exc:
        field, _, problem = str(exc).partition(": ")
        raise ScenarioError(field, problem) from None


def _unique_sets(value: list[str] | None) -> list[str] | None:
    from swarmfield.scenario.overrides import check_unique  # lazy: the CLI starts without the scenario

    return check_unique(value)


SetOption = Annotated[
    list[str] | None,
    typer.Option(
        "--set",
        help="Override a key by dotted path, e.g. controller.repulsive.type=gaussian (each key once).",
        callback=lambda value: _unique_sets(value),
    ),
]


JsonOption = Annotated[bool, typer.Option("--json", help="Print exactly one JSON object on stdout.")]


def _console():
    from rich.console import Console  # lazy

    return Console()


QuietOption = Annotated[bool, typer.Option("--quiet", help="No progress bar.")]


def _fmt(x, depth: int = 0) -> str:
    """A value for the terminal: floats to 6 significant digits (``--json`` keeps them whole), long
    lists as their length and first items."""
    if x is None:
        return "-"
    if isinstance(x, float):
        return f"{x:.6g}"
    if isinstance(x, dict):
        return "{" + ", ".join(f"{k}: {_fmt(v, depth + 1)}" for k, v in x.items()) + "}"
    if isinstance(x, (list, tuple)):
        if len(x) > 6 and depth == 0:
            return f"{len(x):,}: " + ", ".join(_fmt(v, depth + 1) for v in x[:3]) + ", ... (all in --json)"
        return "[" + ", ".join(_fmt(v, depth + 1) for v in x) + "]"
    return str(x)


def _under_bars(label: str, quiet: bool, fn):
    """``fn(bars)`` with progress bars on a terminal (none with --quiet, --json or a pipe), closed after."""
    from swarmfield.view.progress import bars_for  # lazy

    bars = bars_for(label, quiet)
    try:
        return fn(bars)
    finally:
        bars.close()


def _agent_items(items: list[str] | None, option: str, sep: str, convert) -> dict[int, object]:
    """``AGENT<sep>VALUE`` options as {agent: value}; one clear line where one does not parse, or
    where an agent is given twice (one value per agent: the first was once silently replaced)."""
    out: dict[int, object] = {}
    for item in items or []:
        agent, found, value = item.partition(sep)
        try:
            if not found:
                raise ValueError
            j, got = int(agent), convert(value)
        except ValueError:
            raise ScenarioError(option, f"expected AGENT{sep}VALUE, got {item!r}") from None
        if j in out:
            raise ScenarioError(option, f"agent {j} is given twice ({item!r}); give each agent once")
        out[j] = got
    return out


WorkersOption = Annotated[
    int | None,
    typer.Option("--workers", help="Processes of a local Dask cluster (default: one per core); 0 runs here, serially."),
]
