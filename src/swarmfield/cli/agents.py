"""``swarmfield agents``: one process per agent over Zenoh."""

from __future__ import annotations

import sys
from typing import Annotated

import typer

from swarmfield.cli.app import JsonOption, SetOption, _agent_items, _command, _console, _fmt
from swarmfield.errors import ScenarioError


@_command()
def agents(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    transport: Annotated[str, typer.Option("--transport", help="How the agents talk: zenoh.")] = "zenoh",
    lockstep: Annotated[
        bool, typer.Option("--lockstep", help="A barrier per control step: the trajectory of swarmfield run.")
    ] = False,
    host: Annotated[
        str, typer.Option("--host", help="The address the agents listen on (IPv4, IPv6 such as ::1, or a name).")
    ] = "127.0.0.1",
    port: Annotated[
        int | None,
        typer.Option("--port", help="Agent i listens on PORT+i, the observer on PORT+N (default: free ports)."),
    ] = None,
    connect: Annotated[
        list[str] | None,
        typer.Option("--connect", help="Also connect to this Zenoh endpoint (a router), e.g. tcp/10.0.0.1:7447."),
    ] = None,
    timeout: Annotated[float, typer.Option("--timeout", help="Seconds of silence before a neighbour is lost.")] = 2.0,
    kill: Annotated[
        list[str] | None,
        typer.Option("--kill", help="AGENT@T: kill that agent's process at T s, 0 <= T <= duration (a drill)."),
    ] = None,
    set_: SetOption = None,
    json_: JsonOption = False,
) -> int:
    """Fly a scenario as one operating-system process per agent, talking over Zenoh."""
    from swarmfield.fleet.orchestrate import TRANSPORTS, run_agents  # lazy
    from swarmfield.fleet.wire import check_endpoint, endpoint  # lazy
    from swarmfield.metrics.summary import split_per_agent, summary  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    if transport not in TRANSPORTS:
        raise ScenarioError("--transport", f"expected one of {', '.join(TRANSPORTS)}, got {transport!r}")
    scn = load_scenario(scenario, set_ or [])
    ends = tuple(check_endpoint(e) for e in connect or [])
    host = _check_host(host)
    check_endpoint(endpoint(host, 7447), "--host")
    if port is not None and not 0 < port < 65536:
        raise ScenarioError("--port", f"must be a port number, 1 to 65535, got {port}")
    if port is not None and not 0 < port < 65535 - scn.n_agents:
        raise ScenarioError("--port", f"must leave room for {scn.n_agents + 1} ports below 65536, got {port}")
    drills = _agent_items(kill, "--kill", "@", float)
    _agents_warnings(host, ends)
    fleet = run_agents(scn, lockstep, host, port, ends, timeout, drills)
    values = split_per_agent(summary(fleet.result))[0]
    if not lockstep:
        values["measured"] = fleet.measured
    # each only where there is something to say: a clean lockstep run prints the keys of run --json
    events = fleet.events
    if events:
        values["events"] = events
    if fleet.lockstep_lost:
        values["lockstep_lost"] = fleet.lockstep_lost
    elif fleet.live_lost:  # free running: measured, not exact, but the swarm flew blind to a live agent
        values["live_lost"] = fleet.live_lost
    if fleet.dropped:
        values["dropped"] = fleet.dropped
    if fleet.killed:
        values["killed"] = {str(j): t for j, t in sorted(fleet.killed.items())}
    if fleet.died:
        values["died"] = {str(j): d for j, d in sorted(fleet.died.items())}
    if json_:
        print(json_dumps(values))
        return _agents_exit(fleet)
    con = _console()
    mode = "lockstep" if lockstep else "free-running"
    con.print(f"{scn.name}: {scn.n_agents} agent processes over Zenoh, {mode}")
    for key in ("convergence_time", "min_distance", "security_violation"):
        if key in values:
            con.print(f"{key}: {_fmt(values[key])}")
    for e in events:
        what = {"killed": "killed by --kill", "died": f"its process died (exit code {e.get('code')})"}
        text = what.get(e["event"], f"{e['event']} {e.get('neighbour', '')}")
        con.print(f"agent {e['agent']}: {text} at t = {e['t']:.3f} s", markup=False)
    if fleet.measured:
        m = fleet.measured
        con.print(f"measured: information age median {m.get('info_age_p50', 0):.4f} s, p95 {m.get('info_age_p95', 0):.4f} s, "
                  f"loss {m['loss']:.3%}; as a sensing section: {m.get('sensing')}")  # fmt: skip
    if fleet.dropped:
        d = fleet.dropped
        reasons = ", ".join(f"{reason}: {count}" for reason, count in sorted(d["by_reason"].items()))
        con.print(f"dropped {d['total']} messages that were not the schema ({reasons}), "
                  f"counted by {', '.join(d['by_receiver'])}", markup=False, soft_wrap=True)  # fmt: skip
    if fleet.live_lost and not fleet.lockstep_lost:
        con.print(f"free running lost {len(fleet.live_lost)} times a neighbour that was alive (silent for "
                  "--timeout): each was sensed at rest where last heard until heard again", markup=False, soft_wrap=True)  # fmt: skip
    if fleet.lockstep_lost:
        con.print(f"lockstep lost {len(fleet.lockstep_lost)} times a neighbour that was alive: "
                  "this trajectory is not the simulator's", markup=False, soft_wrap=True)  # fmt: skip
    return _agents_exit(fleet)


def _check_host(host: str) -> str:
    """``--host``: an address (IPv4 or IPv6, ``::1`` or ``[::1]``) or name of this machine, where the
    agents can listen; returns it as a socket takes it (an IPv6 address without its brackets).

    Another machine's address (8.8.8.8) cannot be bound, and was a traceback after 200 tries at a
    free port: it is bound here once, on the family of the address, before anything starts."""
    import ipaddress
    import socket

    bare = host.strip()
    if not bare:  # binding "" is every interface: a host never given is not one to listen on
        raise ScenarioError("--host", "is empty: give an address of this machine, such as 127.0.0.1")
    if bare.startswith("[") and bare.endswith("]"):
        bare = bare[1:-1]
    try:
        v6 = isinstance(ipaddress.ip_address(bare), ipaddress.IPv6Address)
    except ValueError:
        v6 = False  # a host name: resolved as it is bound
        bare = host
    if v6 and "%" in bare:
        raise ScenarioError("--host", f"{host!r} has a zone (%...): give a global or loopback IPv6 address")
    sock = socket.socket(socket.AF_INET6 if v6 else socket.AF_INET, socket.SOCK_STREAM)
    try:
        sock.bind((bare, 0))
    except (OSError, UnicodeError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        raise ScenarioError(
            "--host", f"{host!r} is not an address of this machine the agents can listen on ({why})"
        ) from None
    finally:
        sock.close()
    return bare


def _agents_warnings(host: str, ends: tuple[str, ...]) -> None:
    """One line each on stderr, before anything starts: a --host that listens on every interface;
    with --connect, that the run's credentials and access control are off; a TCP --connect endpoint
    where nothing answers (the agents would fly without it), and one of another transport, which is
    not checked."""
    import socket

    if host in ("0.0.0.0", "::"):
        print(f"swarmfield: warning: --host {host}: the agents listen on every network interface of this machine",
              file=sys.stderr)  # fmt: skip
    if ends:  # a router given is not ours to configure: the run's own guard is off (docs/agents.md, "Trust")
        print("swarmfield: warning: --connect: the run's credentials and access control are off, so any process "
              "that reaches the agents' endpoints or the router can publish on the run's keys", file=sys.stderr)  # fmt: skip
    for e in ends:
        proto, _, rest = e.partition("/")
        where, _, port = rest.split("?")[0].split("#")[0].rpartition(":")
        if proto != "tcp":
            print(f"swarmfield: warning: --connect {e}: a {proto} endpoint is not checked before the run; "
                  "if nothing answers there, the agents fly without it", file=sys.stderr)  # fmt: skip
            continue
        try:
            socket.create_connection((where.strip("[]"), int(port)), timeout=2.0).close()
        except OSError as err:
            print(f"swarmfield: warning: --connect {e}: nothing answers ({err.strerror or err}); "
                  "the agents fly without it", file=sys.stderr)  # fmt: skip


def _agents_exit(fleet) -> int:
    """0, or 1 (a failed run) with one line naming the agents whose process died (a ``--kill`` drill
    is not one) and the live neighbours a lockstep run lost (docs/agents.md, "Exit codes")."""
    lines = [line for line in (fleet.died_line(), fleet.lockstep_line()) if line]
    if not lines:
        return 0
    print("swarmfield: error: " + "; ".join(lines), file=sys.stderr)
    return 1
