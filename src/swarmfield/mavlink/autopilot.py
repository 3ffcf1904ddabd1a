"""How PX4 and ArduPilot read a mode request, for the simulated vehicles (``swarmfield sim-vehicle``).

A simulated vehicle flies in one of four ways (its *nav*): ``hold`` (stop and stay, velocity
setpoint zero), ``offboard`` (follow the velocity setpoints it is sent: PX4 OFFBOARD, ArduPilot
GUIDED), ``takeoff`` and ``land``. Each autopilot names them with its own custom modes, and decodes
a mode request its own way (the sources are cited in docs/vehicles.md):

- PX4 (PX4-Autopilot src/modules/commander/Commander.cpp, ``handle_command`` case
  VEHICLE_CMD_DO_SET_MODE): base mode = (uint8) param1, main = (uint8) param2, sub = (uint8) param3.
  With MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in the base mode, the main and sub modes pick the mode; a
  main mode that names none (0, or any number above 255: the old ``6 << 16`` reading casts to 0 on
  x86 and 255 on ARM) picks nothing, and PX4 then *acknowledges* the command (MAV_RESULT_ACCEPTED)
  and leaves the mode as it was. A refused transition is MAV_RESULT_TEMPORARILY_REJECTED. Without
  the custom flag PX4 maps base-mode flags onto mission or manual modes, which a vehicle with no
  mission and no RC cannot enter. The SET_MODE message is split by PX4's receiver
  (mavlink_receiver.cpp ``handle_message_set_mode``) into the same three numbers.
- ArduPilot (libraries/GCS_MAVLink/GCS_Common.cpp ``_set_mode_common``): with the custom flag,
  param2 (or SET_MODE's custom_mode) is the mode number; a number the vehicle has not is
  MAV_RESULT_FAILED; without the flag, MAV_RESULT_DENIED.
"""

from __future__ import annotations

import math

from swarmfield.mavlink.protocol import ARDUPILOT_GUIDED, CUSTOM_MODE_ENABLED, PX4_AUTO_SUB, PX4_MAIN, px4_custom_mode

__all__ = [
    "ACCEPTED",
    "TEMPORARILY_REJECTED",
    "DENIED",
    "UNSUPPORTED",
    "FAILED",
    "px4_mode_for",
    "ardupilot_mode_for",
    "decode_mode_request",
    "initial_mode",
    "mode_name",
]

#: MAV_RESULT values.
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

#: ArduPilot Copter mode numbers the simulated vehicle flies, and how (ArduCopter/mode.h).
ARDUPILOT_MODES = {
    0: ("STABILIZE", "hold"),
    2: ("ALT_HOLD", "hold"),
    4: ("GUIDED", "offboard"),
    5: ("LOITER", "hold"),
    9: ("LAND", "land"),
    16: ("POSHOLD", "hold"),
    17: ("BRAKE", "hold"),
}

#: PX4 (main, sub) modes the simulated vehicle flies, and how.
PX4_MODES = {
    (PX4_MAIN["AUTO"], PX4_AUTO_SUB["LOITER"]): ("AUTO.LOITER", "hold"),
    (PX4_MAIN["AUTO"], PX4_AUTO_SUB["TAKEOFF"]): ("AUTO.TAKEOFF", "takeoff"),
    (PX4_MAIN["AUTO"], PX4_AUTO_SUB["LAND"]): ("AUTO.LAND", "land"),
    (PX4_MAIN["OFFBOARD"], 0): ("OFFBOARD", "offboard"),
}


def px4_mode_for(nav: str) -> int:
    """PX4's HEARTBEAT custom_mode for a nav."""
    for (main, sub), (_, n) in PX4_MODES.items():
        if n == nav:
            return px4_custom_mode(main, sub)
    raise KeyError(nav)


def ardupilot_mode_for(nav: str, current: int) -> int:
    """ArduPilot's custom_mode for a nav: the current one when it already flies so (a takeoff is flown in GUIDED)."""
    if nav == "takeoff" or ARDUPILOT_MODES.get(current, ("", ""))[1] == nav:
        return current
    return {"hold": 5, "offboard": ARDUPILOT_GUIDED, "land": 9}[nav]


def initial_mode(autopilot: str) -> int:
    """The custom_mode a vehicle boots in: PX4 Hold (with no RC it cannot be in a manual mode), ArduPilot STABILIZE."""
    return px4_mode_for("hold") if autopilot == "px4" else 0


def mode_name(autopilot: str, custom_mode: int) -> str:
    """A custom_mode's name, for events and the docs."""
    if autopilot == "px4":
        key = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        return PX4_MODES.get(key, (f"main {key[0]} sub {key[1]}",))[0]
    return ARDUPILOT_MODES.get(custom_mode, (f"mode {custom_mode}",))[0]


def _byte(x: float) -> int:
    """A C cast of a float to uint8_t as PX4's commander does it on x86 (truncation modulo 256)."""
    return int(math.trunc(x)) & 0xFF


def decode_mode_request(autopilot: str, base_mode: float, p2: float, p3: float) -> tuple[int, int | None, str]:
    """A mode request's result: (MAV_RESULT, the new custom_mode or None to keep the mode, why).

    ``base_mode``, ``p2``, ``p3`` are DO_SET_MODE's param1-param3 (or SET_MODE's base_mode and its
    custom_mode split as the autopilot splits it). Non-finite numbers are refused (DENIED) before
    any cast: a C cast of NaN is undefined, and a vehicle must not act on it.
    """
    if not all(math.isfinite(x) for x in (base_mode, p2, p3)):
        return DENIED, None, "a non-finite parameter"
    if autopilot == "px4":
        if not _byte(base_mode) & CUSTOM_MODE_ENABLED:
            return TEMPORARILY_REJECTED, None, "base-mode flags name a mission or manual mode (no mission, no RC)"
        main, sub = _byte(p2), _byte(p3)
        if main == PX4_MAIN["AUTO"]:
            sub = sub or PX4_AUTO_SUB["MISSION"]  # PX4: AUTO with no sub mode is MISSION
        elif main in PX4_MAIN.values():
            sub = 0
        else:
            return ACCEPTED, None, f"main mode {main} names no mode: acknowledged and ignored, as PX4 does"
        if (main, sub) not in PX4_MODES:
            return TEMPORARILY_REJECTED, None, f"main {main} sub {sub} is not flown by this vehicle"
        return ACCEPTED, px4_custom_mode(main, sub), ""
    if not int(base_mode) & CUSTOM_MODE_ENABLED:
        return DENIED, None, "no MAV_MODE_FLAG_CUSTOM_MODE_ENABLED"
    number = int(p2)
    if number != p2 or number not in ARDUPILOT_MODES:
        return FAILED, None, f"mode {p2:g} is not flown by this vehicle"
    return ACCEPTED, number, ""


def nav_of(autopilot: str, custom_mode: int) -> str:
    """How a vehicle in that custom_mode flies (hold, offboard, takeoff or land)."""
    if autopilot == "px4":
        key = ((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)
        return PX4_MODES[key][1]
    return ARDUPILOT_MODES[custom_mode][1]
