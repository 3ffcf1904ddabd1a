"""``swarmfield fly`` and ``swarmfield sim-vehicle``: the MAVLink bridge and simulated vehicles."""

from __future__ import annotations

import signal
import socket
import sys
from pathlib import Path
from typing import Annotated

import numpy as np
import typer

from swarmfield.cli.app import JsonOption, SetOption, _agent_items, _command, _console
from swarmfield.errors import ScenarioError, SwarmfieldError, one_line
from swarmfield.extras import require
from swarmfield.registry import VEHICLES
from swarmfield.runtime import deferred_stops, stop_requested


def _origin(text: str) -> tuple[float, float, float]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) != 3 or not all(np.isfinite(values)):
        raise ScenarioError("--origin", f"expected N,E,D in metres, got {text!r}")
    if max(abs(v) for v in values) > 1e6:  # beyond it every position would read as a telemetry fault
        raise ScenarioError("--origin", f"expected each of N,E,D within 1e6 m, got {text!r}")
    return values


@_command()
def fly(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name.")],
    link: Annotated[
        list[str] | None,
        typer.Option("--link", help="A vehicle's MAVLink address (udpout:HOST:PORT, tcp:HOST:PORT...)."),
    ] = None,
    sysid: Annotated[
        str | None, typer.Option("--sysid", help="Comma-separated system ids, one per agent (default: who answers).")
    ] = None,
    autopilot: Annotated[
        str, typer.Option("--autopilot", help="auto (from the heartbeat), px4 or ardupilot.")
    ] = "auto",
    origin: Annotated[
        str, typer.Option("--origin", help="N,E,D (m) of the scenario's origin in the vehicles' local frame.")
    ] = "0,0,0",
    failsafe: Annotated[
        list[str] | None,
        typer.Option("--failsafe", help="On a lost link: hold, brake or land; AGENT=MODE for one agent."),
    ] = None,
    link_timeout: Annotated[
        float,
        typer.Option("--link-timeout", help="Seconds without telemetry before a link is lost (simulated in lockstep)."),
    ] = 1.0,
    connect_timeout: Annotated[
        float, typer.Option("--connect-timeout", help="Seconds to wait for each vehicle's first heartbeat.")
    ] = 5.0,
    lockstep: Annotated[
        bool,
        typer.Option("--lockstep", help="Tick on the vehicles' telemetry stamps (swarmfield sim-vehicle --lockstep)."),
    ] = False,
    peer_timeout: Annotated[
        float,
        typer.Option("--peer-timeout", help="Lockstep: wall-clock seconds a tick waits for a vehicle before going on."),
    ] = 10.0,
    log: Annotated[Path, typer.Option("--log", help="Parquet log of every message sent and received.")] = Path(
        "fly-log.parquet"
    ),
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing --log file.")] = False,
    signing_key: Annotated[
        Path | None,
        typer.Option(
            "--signing-key", help="MAVLink 2 signing key file (32 bytes, 64 hex digits or 'passphrase: ...')."
        ),
    ] = None,
    dry_run: Annotated[bool, typer.Option("--dry-run", help="Print what would be sent; connect to nothing.")] = False,
    set_: SetOption = None,
    json_: JsonOption = False,
) -> int:
    """Fly a scenario's law on MAVLink vehicles (PX4 OFFBOARD or ArduPilot GUIDED), one link or system id per agent.

    Exit codes: 0 flown to the end; 2 bad input (nothing sent); 3 flown to the end with vehicles
    lost, at fault, taken over (disarmed or switched out of OFFBOARD/GUIDED) or that refused to
    arm or switch (named in one line); 1 an error in the loop (every vehicle sent its failsafe
    first); 130, 143 or 129 interrupted by SIGINT, SIGTERM or SIGHUP (every vehicle braked, the log kept and marked incomplete).
    """
    require("pymavlink", "fly")  # before anything runs: the mavlink extra
    from swarmfield.mavlink.bridge import Bridge  # lazy
    from swarmfield.mavlink.bridge import dry_run as plan  # lazy
    from swarmfield.mavlink.bridge_state import FAILSAFES  # lazy
    from swarmfield.mavlink.flightlog import check_output_file  # lazy
    from swarmfield.mavlink.signing import load_key  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy
    from swarmfield.view.output import json_dumps  # lazy

    scn = load_scenario(scenario, set_ or [])
    ids = None
    if sysid is not None:
        try:
            ids = [int(v) for v in sysid.split(",") if v.strip()]
        except ValueError:
            raise ScenarioError("--sysid", f"expected comma-separated whole numbers, got {sysid!r}") from None
    default = None
    per_agent = {}
    for item in failsafe or []:
        if "=" in item:
            for i, mode in _agent_items([item], "--failsafe", "=", str).items():
                if per_agent.get(i, mode) != mode:  # which one was meant cannot be told
                    raise ScenarioError("--failsafe", f"agent {i} given both {per_agent[i]} and {mode}")
                per_agent[i] = mode
        elif item in FAILSAFES:
            if default not in (None, item):
                raise ScenarioError("--failsafe", f"given both {default} and {item} for every agent")
            default = item
        else:
            raise ScenarioError("--failsafe", f"expected one of {', '.join(FAILSAFES)} or AGENT=MODE, got {item!r}")
    for name, value in (("--link-timeout", link_timeout), ("--connect-timeout", connect_timeout),
                        ("--peer-timeout", peer_timeout)):  # fmt: skip
        if not (value > 0 and np.isfinite(value)):
            raise ScenarioError(name, f"must be > 0 s, got {value}")
        limit = 60.0 if name == "--link-timeout" else 3600.0  # beyond it a lost vehicle is never declared lost
        if value > limit:
            raise ScenarioError(name, f"must be at most {limit:g} s, got {value:g}")
    default = default or "brake"
    where = _origin(origin)
    for i in per_agent:  # what the bridge refuses, refused before a dry run too
        if not 0 <= i < scn.n_agents:
            raise ScenarioError("--failsafe", f"agent {i} is not in 0..{scn.n_agents - 1}")
    key = None if signing_key is None else load_key(signing_key)
    if dry_run:
        _same_vehicle_twice(list(link or []), ids)
        for line in plan(scn, list(link or []), ids, autopilot, where):
            print(line)
        return 0
    # the stream file opened below is the probe that the folder takes a file
    check_output_file(log, "--log", force, probe=False)
    bridge = Bridge(
        scn, list(link or []), ids, autopilot, where, default, per_agent, link_timeout, lockstep, connect_timeout,
        peer_timeout, key,
    )  # fmt: skip
    try:  # the log streams to a file beside --log as the flight goes (mavlink.flightlog): found writable now
        bridge.log.open(log)
    except OSError as err:
        raise ScenarioError("--log", f"cannot write a file in {log.parent} ({err.strerror or err})") from None
    failure = None
    stop = None
    log_error = None
    try:
        bridge.connect()
        bridge.arm()
        report = bridge.fly()
    except SwarmfieldError:
        raise
    except KeyboardInterrupt as exc:
        stop = exc
        raise
    except Exception as exc:  # noqa: BLE001 - the loop's own error: the vehicles got their failsafe (Bridge.fly)
        failure = exc
    finally:
        # the log and the one JSON object are written whole: a further signal here is recorded, not raised
        with deferred_stops():
            bridge.close()
            if bridge.started:  # commands went out: the log is kept, an interrupted flight's too
                outcome = "complete" if bridge.complete else ("error" if failure is not None else "interrupted")
                try:
                    bridge.log.write(log, bridge.complete, outcome)
                except OSError as err:  # the vehicles already had their failsafe: one line, not a traceback
                    kept = f"; the rows so far stay in {bridge.log.stream}" if bridge.log.stream else ""
                    log_error = f"the log could not be written to {log} ({err.strerror or err}){kept}"
            else:  # nothing was sent: no log
                bridge.log.discard()
            if stop is not None:
                stop.signum = stop_requested() or getattr(stop, "signum", signal.SIGINT)  # the latest, said once
                if log_error is not None:
                    stop.resume = f"every vehicle was sent its failsafe; {log_error}"
                elif not getattr(stop, "resume", None) and bridge.started:
                    # a second signal during the shutdown carries no line of its own: the log was still written
                    stop.resume = f"the log so far is in {log} (swarmfield.complete: false)"
                elif bridge.started:  # the arming's own line (what the vehicles were sent), and where the log is
                    stop.resume = f"{stop.resume}; the log so far is in {log} (swarmfield.complete: false)"
                if json_:  # the one JSON object --json promises, marked interrupted
                    name = signal.Signals(getattr(stop, "signum", signal.SIGINT)).name
                    kept = None if log_error or not bridge.started else str(log)
                    print(json_dumps({"complete": False, "interrupted": name, "started": bridge.started, "log": kept}))
    if failure is not None:
        what = one_line(f"{type(failure).__name__}: {failure}", 300)
        kept = (
            f"every vehicle was sent its failsafe; {log_error or f'the log so far is in {log} (incomplete)'}"
            if bridge.started
            else "nothing was sent to the vehicles"
        )
        print(f"swarmfield: error: fly: {what}; {kept}", file=sys.stderr)
        return 1
    report["log"] = None if log_error else str(log)
    if not report["complete"]:  # stopped by a signal: the vehicles were braked, the log kept
        interrupt = KeyboardInterrupt()
        interrupt.signum = stop_requested() or signal.SIGINT
        interrupt.t_reached = bridge.t
        kept = log_error or f"the log so far is in {log} (swarmfield.complete: false)"
        interrupt.resume = f"every vehicle was braked; {kept}"
        if json_:  # the one JSON object --json promises, marked interrupted
            report["interrupted"] = signal.Signals(interrupt.signum).name
            print(json_dumps(report))
        raise interrupt
    if log_error is not None:
        if json_:
            print(json_dumps(report))
        print(
            f"swarmfield: error: --log: {log_error}; the flight ran to its end (every vehicle braked)", file=sys.stderr
        )
        return 1
    if json_:
        print(json_dumps(report))
    else:
        con = _console()
        t_c = report["convergence_time"]
        d = report["min_distance"]
        con.print(f"flew {scn.name}: {report['ticks']} ticks of {report['control_period']:g} s; "
                  f"t_c = {'not converged' if t_c is None else f'{t_c:.3f} s'}, least distance "
                  f"{'n/a' if d is None else f'{d:.3f} m'}")  # fmt: skip
        for e in report["events"]:
            who = e.get("link") or ("fleet" if e["agent"] == -1 else f"agent {e['agent']}")
            con.print(f"{who}: {e['event']} at t = {e['t']:.3f} s ({e.get('why') or e.get('failsafe')})")
        if report["clock_slips"]:
            con.print(f"the control clock slipped {report['clock_slips']} time(s) (ticks more than "
                      f"{report['clock_slip_tolerance']:g} s late; the latest {report['worst_lag']:.3f} s)")  # fmt: skip
        for lk, address in zip(report["links"], link or [], strict=False):
            if lk.get("foreign_datagrams"):
                con.print(f"{address}: {lk['foreign_datagrams']} datagram(s) from foreign addresses dropped")
        con.print(f"{report['messages_sent']} messages sent, {report['messages_received']} received; log: {log}")
    out = bridge.left_out_line()
    if out:
        print(f"swarmfield: flight ended with {out}", file=sys.stderr)
        return 3
    return 0


@_command("recover-log")
def recover_log(
    stream: Annotated[Path, typer.Argument(help="The stream file a killed fly left: <log>.<random>.inflight.arrows.")],
    log: Annotated[
        Path | None, typer.Option("--log", help="The Parquet log to write (default: the flight's --log).")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help="Overwrite an existing log.")] = False,
) -> None:
    """The Parquet log of a fly killed outright, from its stream file (marked incomplete, outcome killed)."""
    require("pyarrow", "recover-log")
    from swarmfield.mavlink.flightlog import recover  # lazy

    out = recover(stream, log, overwrite=force)
    print(f"recovered {out} from {stream} (swarmfield.complete: false, outcome: killed)")


@_command("sim-vehicle")
def sim_vehicle(
    scenario: Annotated[str, typer.Argument(help="A scenario file or a built-in name (its vehicles: multirotor).")],
    port: Annotated[int, typer.Option("--port", help="Vehicle i listens on 127.0.0.1:PORT+i, system id i+1.")] = 14540,
    autopilot: Annotated[str, typer.Option("--autopilot", help="px4 or ardupilot: whose mode protocol.")] = "px4",
    lockstep: Annotated[
        bool, typer.Option("--lockstep", help="Advance a tick once every vehicle has its setpoint (deterministic).")
    ] = False,
    speed: Annotated[
        float | None, typer.Option("--speed", help="Without --lockstep: simulated seconds per second (1).")
    ] = None,
    silence: Annotated[
        list[str] | None, typer.Option("--silence", help="AGENT@T: that vehicle's link goes silent at T s.")
    ] = None,
    refuse_arm: Annotated[
        list[int] | None, typer.Option("--refuse-arm", help="An agent whose vehicle denies arming.")
    ] = None,
    setpoint_timeout: Annotated[
        float,
        typer.Option(
            "--setpoint-timeout", help="Offboard-loss timeout, s (PX4 COM_OF_LOSS_T, ArduPilot GUID_TIMEOUT)."
        ),
    ] = 0.5,
    final: Annotated[
        Path | None, typer.Option("--final", help="Write the final states and events here (JSON).")
    ] = None,
    telemetry: Annotated[
        str,
        typer.Option(
            "--telemetry", help="local_position_ned, or odometry (velocity on body axes, FRD, with the attitude)."
        ),
    ] = "local_position_ned",
    home: Annotated[
        str | None,
        typer.Option("--home", help="LAT,LON,ALT (deg, deg, m AMSL) of the local frame's origin (PX4 SITL's)."),
    ] = None,
    vehicle: Annotated[
        str | None,
        typer.Option(
            "--vehicle",
            help="multirotor or rotorpy (RotorPy's quadrotors, attitude and rotors): the model every vehicle flies "
            "(swarm.vehicle; its parameters by --set swarm.vehicle={type: rotorpy, parameters: crazyflie}).",
        ),
    ] = None,
    signing_key: Annotated[
        Path | None,
        typer.Option("--signing-key", help="MAVLink 2 signing key file: sign all, accept only frames signed with it."),
    ] = None,
    set_: SetOption = None,
) -> None:
    """Simulated MAVLink vehicles on 127.0.0.1, one per agent, flying swarmfield's vehicle model."""
    require("pymavlink", "sim-vehicle")  # before anything runs: the mavlink extra
    from swarmfield.mavlink.flightlog import check_output_file  # lazy
    from swarmfield.mavlink.signing import load_key  # lazy
    from swarmfield.mavlink.simstate import DEFAULT_HOME  # lazy
    from swarmfield.mavlink.simvehicle import SimFleet  # lazy
    from swarmfield.scenario.load import load_scenario  # lazy

    if vehicle is not None:  # a model that tracks a velocity setpoint, as a MAVLink vehicle does
        able = [n for n, cls in VEHICLES.items() if cls.tracks_setpoint]
        if vehicle not in able:
            raise ScenarioError("--vehicle", f"{' or '.join(able)}, got {vehicle!r}")
    scn = load_scenario(scenario, [*(set_ or []), *([f"swarm.vehicle={vehicle}"] if vehicle else [])])
    key = None if signing_key is None else load_key(signing_key)
    if not 0 < port < 65536:
        raise ScenarioError("--port", f"must be a port number, 1 to 65535, got {port}")
    if not port < 65536 - scn.n_agents:
        raise ScenarioError("--port", f"must leave room for {scn.n_agents} ports below 65536, got {port}")
    if lockstep and speed is not None:  # lockstep ticks when the setpoints are in: no pace to set
        raise ScenarioError("--speed", "paces the real-time clock: not with --lockstep, which ticks on the setpoints")
    speed = 1.0 if speed is None else speed
    if not (speed > 0 and np.isfinite(speed)):
        raise ScenarioError("--speed", f"must be > 0, got {speed}")
    if not 0 < setpoint_timeout <= 60:
        raise ScenarioError("--setpoint-timeout", f"must be in (0, 60] s, got {setpoint_timeout}")
    silent = _agent_items(silence, "--silence", "@", float)
    for i, at in silent.items():
        if not 0 <= i < scn.n_agents:
            raise ScenarioError("--silence", f"agent {i} is not in 0..{scn.n_agents - 1}")
        if not (np.isfinite(at) and at >= 0):
            raise ScenarioError("--silence", f"agent {i}: the time must be finite and >= 0 s, got {at}")
    if final is not None:  # checked before any port opens: a flight is not lost to a bad path at its end
        check_output_file(final, "--final", force=True)  # a file there is replaced at the end
    home_at = DEFAULT_HOME
    if home is not None:
        try:
            home_at = tuple(float(h) for h in home.split(","))
        except ValueError:
            raise ScenarioError("--home", f"expected LAT,LON,ALT (three numbers), got {home!r}") from None
        if len(home_at) != 3:
            raise ScenarioError("--home", f"expected LAT,LON,ALT (three numbers), got {home!r}")
    fleet = SimFleet(
        scn, port, autopilot, lockstep, speed, silent, tuple(refuse_arm or ()), setpoint_timeout, telemetry=telemetry,
        home=home_at, signing_key=key,
    )  # fmt: skip
    try:
        report = fleet.run(out=final)
    finally:
        fleet.close()
    ignored = sum(sum(d.values()) for d in report["setpoints_ignored"])
    print(
        f"simulated {fleet.n} vehicles to t = {report['t']:.3f} s; events: {len(report['events']) + sum(report['events_left_out'].values())}; "
        f"setpoints ignored or not fully flown: {ignored}; commands denied: {sum(report['commands_denied'])}; "
        f"messages dropped: {sum(report['messages_dropped'])}; garbage datagrams: {sum(report['garbage_datagrams'])}; "
        f"clock slips: {report['clock_slips']}"
    )
    signum = stop_requested()
    if signum is not None:  # stopped by SIGINT or SIGTERM: said, and exit 130 or 143
        stop = KeyboardInterrupt()
        stop.signum = signum
        stop.t_reached = report["t"]
        stop.resume = "the simulated vehicles stopped" + (
            "" if final is None else f"; their final states are in {final}"
        )
        raise stop


def _same_vehicle_twice(links: list[str], ids: list[int] | None) -> None:
    """A dry run's check of what the bridge refuses at connect: one vehicle under two addresses
    (``localhost`` and ``127.0.0.1``) given to two agents."""
    seen: dict[tuple, int] = {}
    for i, text in enumerate(links):
        proto, _, rest = text.partition(":")
        host, _, port = rest.rpartition(":")
        try:
            where = (proto, socket.gethostbyname(host.strip("[]")) if host else host, port)
        except OSError:  # not resolvable here: the connect says so
            continue
        key = (where, None if ids is None or len(links) == 1 else ids[i])
        if key in seen:
            raise ScenarioError("--link", f"agents {seen[key]} and {i} are one vehicle ({text}): one vehicle per agent")
        seen[key] = i
