"""``swarmfield bench``: the benchmarks."""

from __future__ import annotations

from typing import Annotated

import typer

from swarmfield.cli.app import JsonOption, QuietOption, WorkersOption, _command, _console, _under_bars
from swarmfield.engine.budget import machine_memory
from swarmfield.errors import ScenarioError

#: What a benched step holds per agent at most (bytes): the filtered step's peak, with room; a size
#: whose swarm would not fit in the machine's memory is refused before any array is made.
BYTES_PER_AGENT = 2048
#: The most timed steps per size: a bench is figures, not a soak.
MAX_STEPS = 10_000


def _sizes(text: str, option: str) -> list[int]:
    try:
        ns = [int(float(s)) for s in text.split(",") if s.strip()]
    except (ValueError, OverflowError):
        raise ScenarioError(option, f"expected numbers separated by commas, got {text!r}") from None
    if not ns or min(ns) < 2:
        raise ScenarioError(option, "every size must be at least 2")
    memory = machine_memory()
    if memory is not None and max(ns) * BYTES_PER_AGENT > memory:
        raise ScenarioError(
            option,
            f"{max(ns):.3g} agents need about {max(ns) * BYTES_PER_AGENT / 1e9:.3g} GB to bench, and this machine "
            f"has {memory / 1e9:.3g} GB available: give smaller sizes",
        )
    return ns


def _law_names(text: str | None, dim: int | None, option: str) -> tuple[str, ...] | None:
    """The laws ``option`` names (any registered), None where it names none (the bench's own)."""
    from swarmfield.benchmarks.laws import check_laws  # lazy

    if text is None:
        return None
    return check_laws((s.strip() for s in text.split(",") if s.strip()), dim, option)


@_command("bench")
def bench_cmd(
    sizes: Annotated[
        str, typer.Option("--sizes", help="Comma-separated swarm sizes, e.g. 1e3,1e4,1e5,1e6.")
    ] = "1e3,1e4,1e5,1e6",
    dim: Annotated[int, typer.Option("--dim", help="2 or 3.")] = 3,
    steps: Annotated[int, typer.Option("--steps", help="Timed RK4 steps per size (after one warm-up).")] = 5,
    no_baseline: Annotated[bool, typer.Option("--no-baseline", help="Skip the cKDTree baseline.")] = False,
    batch: Annotated[
        bool,
        typer.Option("--batch", help="Also: Case I runs per second through the batch loop against a loop of simulate."),
    ] = False,
    runs: Annotated[int, typer.Option("--runs", help="With --batch: Case I runs through sweep.")] = 1000,
    workers: WorkersOption = None,
    laws: Annotated[
        bool, typer.Option("--laws", help="Also: ms per step of every law, with and without the safety filter.")
    ] = False,
    law_sizes: Annotated[str, typer.Option("--law-sizes", help="With --laws: the swarm sizes.")] = "2e4,1e6",
    law_names: Annotated[
        str | None,
        typer.Option(
            "--law-names", help="With --laws: which laws, comma-separated, any registered (default: the five built-in)."
        ),
    ] = None,
    batch_laws: Annotated[
        str | None,
        typer.Option(
            "--batch-laws",
            help="With --batch: the by-law rows' laws, comma-separated, any registered, unfiltered "
            "(default: its own rows, filters included).",
        ),
    ] = None,
    contention: Annotated[
        bool, typer.Option("--contention", help="Also: each size again with one CPU-bound process on a core.")
    ] = False,
    peers: Annotated[
        bool,
        typer.Option("--peers", help="Also: swarmfield against each peer it can import (pyrvo, rvo23d, vmas)."),
    ] = False,
    peer_scale: Annotated[
        float, typer.Option("--peer-scale", help="With --peers: shorten every run by this factor, in (0, 1].")
    ] = 1.0,
    json_: JsonOption = False,
    quiet: QuietOption = False,
) -> None:
    """Time an exact RK4 step at several swarm sizes against a baseline and a bandwidth bound."""
    from swarmfield.benchmarks.steps import bench  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    ns = _sizes(sizes, "--sizes")
    law_ns = _sizes(law_sizes, "--law-sizes") if laws else []
    if dim not in (2, 3):
        raise ScenarioError("--dim", f"must be 2 or 3, got {dim}")
    chosen = _law_names(law_names, dim, "--law-names") if laws else None
    batch_chosen = _law_names(batch_laws, None, "--batch-laws") if batch else None
    if not 1 <= steps <= MAX_STEPS:
        raise ScenarioError("--steps", f"must be 1 to {MAX_STEPS:,}, got {steps}")
    if batch:
        _check_batch(runs, workers)
    if peers and not 0.0 < peer_scale <= 1.0:
        raise ScenarioError("--peer-scale", f"must be in (0, 1], got {peer_scale}")
    con = _console()
    log = (lambda m: None) if json_ else (lambda m: con.print(m))

    def measure(bars) -> dict:
        report = bench(ns, dim=dim, steps=steps, baseline=not no_baseline, log=log, progress=bars)
        if contention:
            from swarmfield.benchmarks.steps import contention as busy_core  # lazy

            report["contention"] = busy_core(ns, dim=dim, steps=max(steps, 10), log=log, progress=bars)
        if laws:
            from swarmfield.benchmarks.laws import LAWS as BENCH_LAWS  # lazy
            from swarmfield.benchmarks.laws import bench_laws  # lazy

            report["laws"] = bench_laws(law_ns, laws=chosen or BENCH_LAWS, dim=dim, log=log, progress=bars)
        if batch:
            from swarmfield.benchmarks.batch import batch_throughput  # lazy

            report["batch"] = batch_throughput(runs, workers, log=log, progress=bars, laws=batch_chosen)
        if peers:
            from swarmfield.benchmarks.peers import bench_peers  # lazy

            try:
                from swarmfield.envs.gym import SwarmVectorEnv  # lazy; needs the rl extra
            except ImportError:
                SwarmVectorEnv = None  # VMAS then skipped, and said so
            got = bench_peers(peer_scale, SwarmVectorEnv, log=log, progress=bars)
            report["peers"], report["peers_skipped"] = got["peers"], got["skipped"]
        return report

    report = _under_bars("bench", quiet or json_, measure)
    if json_:
        print(json_dumps(report))
        return
    _print_bench(con, report, dim)


def _check_batch(runs: int, workers: int | None) -> None:
    if runs < 2:
        raise ScenarioError("--runs", f"must be at least 2, got {runs}")
    if workers is not None and workers < 1:
        raise ScenarioError("--workers", f"a local cluster needs at least 1 process, got {workers}")


def _print_bench(con, report: dict, dim: int) -> None:
    from rich.table import Table  # lazy

    m = report["machine"]
    table = Table(
        title=f"RK4 step, dt = 1 ms, {dim}-D, {m['cpus']} CPUs ({m['threads']} threads, {m['threading_layer']}), "
        f"triad {m['stream_triad_GBps']:.1f} GB/s"
    )
    for col in (
        "N",
        "swarmfield s/step",
        "baseline s/step",
        "speedup",
        "bound s/step",
        "agent-steps/s",
        "peak B/agent",
    ):
        table.add_column(col)
    for r in report["results"]:
        table.add_row(
            str(r["n"]),
            f"{r['swarmfield_s_per_step']:.4g}",
            "-" if r["baseline_s_per_step"] is None else f"{r['baseline_s_per_step']:.4g}",
            "-" if r["speedup"] is None else f"{r['speedup']:.1f}x",
            f"{r['bound_s_per_step']:.3g}",
            f"{r['agent_steps_per_s']:.3g}",
            f"{r['peak_bytes_per_agent']:.0f}",
        )
    con.print(table)
    if "contention" in report:
        busy = Table(title="One CPU-bound process on a core (fair share on 2 cores: 2x)")
        for col in ("N", "quiet s/step", "busy s/step", "slowdown"):
            busy.add_column(col)
        for r in report["contention"]:
            busy.add_row(
                str(r["n"]), f"{r['quiet_s_per_step']:.4g}", f"{r['busy_s_per_step']:.4g}", f"{r['slowdown']:.2f}x"
            )
        con.print(busy)
    if "laws" in report:
        lt = Table(title="Laws: ms per step (RK4, dt = 1 ms; behind the filter its command is held over the step)")
        for col in ("N", "law", "safety", "ms/step", "vs thesis", "peak B/agent", "engine"):
            lt.add_column(col)
        for r in report["laws"]:
            ratio = "-" if r["vs_thesis"] is None else f"{r['vs_thesis']:.2f}x"
            lt.add_row(
                str(r["n"]), r["law"], r["safety"], f"{r['s_per_step'] * 1e3:.4g}", ratio,
                f"{r['peak_bytes_per_agent']:.0f}", r["engine"],
            )  # fmt: skip
        con.print(lt)
    if "batch" in report:
        _print_batch(report["batch"])
    for r in report.get("peers", []):
        print(
            f"peer {r['peer']}: {r['scenario']}, N = {r['n']}, {r['dim']}-D: peer {r['peer_s']:.4g} s, "
            f"swarmfield {r['swarmfield_s']:.4g} s, swarmfield/peer {r['ratio']:.2f}"
        )
    for r in report.get("peers_skipped", []):
        print(f"peer {r['peer']}: skipped, {r['reason']} ({r['install']})")


def _print_batch(r: dict) -> None:
    s = r["sweep"]
    print(f"{r['workload']}; {r['machine']['cpus']} CPUs")
    print(
        f"sweep, {r['workers']} processes: {r['runs']} runs in {s['wall_s']:.2f} s = {s['runs_per_s']:.1f} runs/s "
        f"(cluster start {s['cluster_start_s']:.2f} s; {s['runs_per_s_after_start']:.1f} runs/s after it)"
    )
    e, lo = r["engine"], r["loop"]
    print(f"batch loop in this process: {e['runs']} runs in {e['wall_s']:.2f} s = {e['runs_per_s']:.1f} runs/s")
    print(f"loop of simulate(): {lo['runs']} runs in {lo['wall_s']:.2f} s = {lo['runs_per_s']:.1f} runs/s")
    print(f"sweep / loop = {r['sweep_over_loop']:.1f}x; batch loop / loop = {r['engine_over_loop']:.1f}x")
    for row in r.get("laws", []):
        print(
            f"  {row['law']} ({row['safety']}): a batch of {row['runs']} runs {row['runs_per_second']:.1f} runs/s; "
            f"loop of simulate() {row['baseline_runs_per_second']:.1f} runs/s "
            f"({row['runs_per_second'] / row['baseline_runs_per_second']:.1f}x)"
        )
