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
    "nav_of",
    "parameters",
    "encode_param",
    "decode_param",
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


#: MAV_PARAM_TYPE values used.
INT32, REAL32 = 6, 9


def parameters(autopilot: str, setpoint_timeout: float, system_id: int) -> dict[str, list]:
    """The vehicle's parameters, {name: [value, MAV_PARAM_TYPE]}, under each autopilot's own names.

    PX4 (src/modules/commander/commander_params.c, navigator's mission_params.c, mc_pos_control's
    params): COM_OF_LOSS_T (offboard-loss timeout, s), COM_OBL_RC_ACT (its action: 4 Land, 5 Hold;
    the ones that need an RC, 0-2, are refused: the simulated vehicle has none), COM_DISARM_LAND
    (s on the ground after a landing before the motors stop), MIS_TAKEOFF_ALT (m above home),
    MPC_TKO_SPEED and MPC_LAND_SPEED (m/s). ArduPilot (ArduCopter/Parameters.cpp): GUID_TIMEOUT
    (s), LAND_SPEED (cm/s), PILOT_TKOFF_ALT (cm), PILOT_SPEED_UP (cm/s). MAV_SYS_ID / SYSID_THISMAV
    are read-only here.
    """
    if autopilot == "px4":
        return {
            "COM_OF_LOSS_T": [float(setpoint_timeout), REAL32],
            "COM_OBL_RC_ACT": [5, INT32],
            "COM_DISARM_LAND": [2.0, REAL32],
            "MIS_TAKEOFF_ALT": [2.5, REAL32],
            "MPC_TKO_SPEED": [1.5, REAL32],
            "MPC_LAND_SPEED": [0.7, REAL32],
            "MAV_SYS_ID": [int(system_id), INT32],
        }
    return {
        "GUID_TIMEOUT": [float(setpoint_timeout), REAL32],
        "LAND_SPEED": [50, INT32],
        "PILOT_TKOFF_ALT": [250.0, REAL32],
        "PILOT_SPEED_UP": [250, INT32],
        "SYSID_THISMAV": [int(system_id), INT32],
    }


#: The values a parameter may be set to (a set refused replies with the value kept, as the protocol does).
#: PX4's speeds as PX4 bounds them: MPC_TKO_SPEED [1, 5] m/s and MPC_LAND_SPEED >= 0.6 m/s
#: (PX4-Autopilot src/modules/mc_pos_control/multicopter_takeoff_land_params.c), MPC_LAND_SPEED at
#: most 4 m/s, the largest MPC_Z_VEL_MAX_DN that caps every descent
#: (multicopter_position_control_limits_params.c).
PARAM_CHECKS = {
    "COM_OF_LOSS_T": lambda v: 0 < v <= 60,
    "COM_OBL_RC_ACT": lambda v: v in (4, 5),
    "COM_DISARM_LAND": lambda v: 0 <= v <= 20,
    "MIS_TAKEOFF_ALT": lambda v: 0 < v <= 100,
    "MPC_TKO_SPEED": lambda v: 1 <= v <= 5,  # PX4's @min 1, @max 5
    "MPC_LAND_SPEED": lambda v: 0.6 <= v <= 4,  # PX4's @min 0.6; the descent is capped at MPC_Z_VEL_MAX_DN <= 4
    "GUID_TIMEOUT": lambda v: 0 < v <= 60,
    "LAND_SPEED": lambda v: 5 <= v <= 500,
    "PILOT_TKOFF_ALT": lambda v: 0 < v <= 10000,
    "PILOT_SPEED_UP": lambda v: 5 <= v <= 1000,
}


def encode_param(autopilot: str, value, kind: int) -> float:
    """A PARAM_VALUE's float: PX4 puts an integer's bytes in it (PARAM_ENCODE_BYTEWISE), ArduPilot casts."""
    if kind == INT32 and autopilot == "px4":
        import struct

        return struct.unpack("<f", struct.pack("<i", int(value)))[0]
    return float(value)


def decode_param(autopilot: str, raw: float, kind: int):
    """A PARAM_SET's value, decoded as :func:`encode_param` encodes it (None when it is no number)."""
    if kind == INT32:
        if autopilot == "px4":
            import struct

            return struct.unpack("<i", struct.pack("<f", raw))[0]
        return int(raw) if math.isfinite(raw) and raw == int(raw) else None
    return float(raw) if math.isfinite(raw) else None
