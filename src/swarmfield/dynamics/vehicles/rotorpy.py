"""``rotorpy``: each agent a RotorPy multirotor, rigid body and rotors, under RotorPy's SE3 controller.

RotorPy (github.com/spencerfolk/rotorpy, the ``rotorpy`` extra) models a multirotor as a rigid
body driven by rotors with first-order speed dynamics (``rotorpy/vehicles/multirotor.py``,
``Multirotor._s_dot_fn`` and ``compute_body_wrench``: thrust k_eta w^2, yaw moment k_m w^2, and
with ``aero`` parasitic drag, rotor drag, induced inflow and translational lift), and flies it with
a geometric controller on SE(3) (``rotorpy/controllers/quadrotor_control.py``, ``SE3Control``: a
desired force from position and velocity errors plus the acceleration feed-forward, an attitude
that points the thrust along it, PD attitude control, and the rotor speeds by allocation).

Here the law's command a_c becomes the controller's flat output each control period:

``setpoint: velocity`` (default)
    the velocity setpoint s moves with the command (s' = a_c, as the ``multirotor`` model's) and the
    flat output is (x = the vehicle's own position, x_dot = s, x_ddot = a_c): SE3Control's velocity
    loop tracks s with a_c fed forward, F = m (-k_d (v - s) + a_c + g).
``setpoint: acceleration``
    the flat output is (x, x_dot = the vehicle's own, x_ddot = a_c): F = m (a_c + g), the command
    flown through the attitude and rotor dynamics alone.

The controller runs at ``control_rate`` (RotorPy's ``simulate`` calls it once per step), the rotor
speeds it commands are held over its period (clipped to the rotors' range, as ``Multirotor.step``
does) and the 16-dimensional state is integrated over the period with classical RK4. The engine
holds the law's command over each of its steps (a sampled controller), and the vehicle integrates
its own step at the end of the engine's.

Two forms (``form``):

``numpy`` (default)
    every agent at once: :class:`Bodies` is RotorPy's model and controller written over arrays (B, n)
    with per-agent parameters, so parameter sets mix in one swarm. Its numbers are RotorPy's own to
    the integrator's error (tests/dynamics/test_rotorpy.py flies both).
``loop``
    RotorPy's own objects (``Multirotor.step`` with its RK45, ``SE3Control.update``), one call per agent
    per control period: the reference, and slow (docs/benchmarks.md measures both).

The record keeps each agent's attitude (quaternion, [x, y, z, w], body to world) and rotor speeds
(rad/s); an agent is *limited* while a commanded rotor speed was outside the rotors' range.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from swarmfield.config.types import PositiveFloat, StrictModel
from swarmfield.dynamics.vehicles.base import VehicleModel
from swarmfield.errors import ScenarioError
from swarmfield.extras import require

__all__ = ["RotorPy", "RotorPyParams", "Bodies", "PARAMETER_SETS", "quad_params", "GRAVITY"]

#: RotorPy's gravity (``Multirotor.g``, ``SE3Control.g``), m/s^2.
GRAVITY = 9.81

#: The parameter sets RotorPy ships (``rotorpy/vehicles/<name>_params.py``, ``quad_params``).
PARAMETER_SETS = ("crazyflie", "crazyfliebrushless", "hummingbird", "px4_sihsim_quadx")

#: SE3Control's position-loop gains (``quadrotor_control.py``: kp_pos, kd_pos), the same for every set.
KP_POS = np.array([6.5, 6.5, 15.0])
KD_POS = np.array([4.0, 4.0, 9.0])

_FORMS = {"numpy": 0.0, "loop": 1.0}
_SETPOINTS = {"velocity": 0.0, "acceleration": 1.0}


def quad_params(name: str) -> dict:
    """RotorPy's parameter set ``name`` (a dict of ``rotorpy/vehicles/<name>_params.py``)."""
    require("rotorpy", "swarm.vehicle: rotorpy")
    from importlib import import_module

    return import_module(f"rotorpy.vehicles.{name}_params").quad_params


class RotorPyParams(StrictModel):
    """A RotorPy multirotor: its parameter set, what the command sets, the controller's rate."""

    #: The RotorPy parameter set (:data:`PARAMETER_SETS`).
    parameters: str = "hummingbird"
    setpoint: Literal["velocity", "acceleration"] = "velocity"
    #: Hz: SE3Control's rate (its rotor commands held over the period, the dynamics integrated under them).
    control_rate: PositiveFloat = 500.0
    #: RotorPy's aerodynamic wrenches (``Multirotor(aero=True)``): drag, rotor drag, translational lift.
    aero: bool = True
    form: Literal["numpy", "loop"] = "numpy"


def _geometry(p: dict) -> tuple[np.ndarray, np.ndarray]:
    pos = np.array([p["rotor_pos"][k] for k in p["rotor_pos"]], dtype=np.float64)  # (4, 3), RotorPy's order
    return pos, np.asarray(p["rotor_directions"], dtype=np.float64)


def max_thrust_acceleration(p: dict) -> float:
    """The thrust over the mass with every rotor at its top speed, m/s^2."""
    return p["num_rotors"] * p["k_eta"] * p["rotor_speed_max"] ** 2 / p["mass"]


class RotorPy(VehicleModel):
    """The model of the module docstring."""

    Params = RotorPyParams
    #: it has a state of its own (attitude, body rates, rotor speeds) and steps it itself
    stateful = True
    #: its SE3 controller tracks a velocity setpoint (the flat output's velocity)
    tracks_setpoint = True
    #: and takes the command as the flat output's acceleration, fed forward
    takes_feedforward = True

    @classmethod
    def vertical_loop(cls, params: RotorPyParams) -> tuple[float, float]:
        """SE3Control's velocity gain (1 / kd_z) and the thrust margin T_max/m - g."""
        return 1.0 / float(KD_POS[2]), max_thrust_acceleration(quad_params(params.parameters)) - GRAVITY

    @classmethod
    def check_tracking(cls, params: RotorPyParams, where: str) -> None:
        """With ``setpoint: acceleration`` the command is the flat output's acceleration and no velocity
        setpoint is tracked."""
        if params.setpoint != "velocity":
            raise ScenarioError(f"{where}.setpoint", "a MAVLink vehicle tracks velocity setpoints: use velocity")

    @classmethod
    def recorded(cls, params: dict) -> dict:
        """The form that ran is written out, so that a record says which (its default is implicit)."""
        return {**params, "form": params.get("form", "numpy")}

    @classmethod
    def check(cls, params: RotorPyParams, where: str) -> None:
        if params.parameters not in PARAMETER_SETS:
            raise ScenarioError(
                f"{where}.parameters",
                f"unknown RotorPy parameter set {params.parameters!r}; one of {list(PARAMETER_SETS)}",
            )
        p = quad_params(params.parameters)
        if p["num_rotors"] != 4:
            raise ScenarioError(
                f"{where}.parameters", f"{params.parameters!r} has {p['num_rotors']} rotors; only quadrotors fly here"
            )

    @classmethod
    def check_command(cls, params: RotorPyParams, max_acceleration: float, where: str) -> None:
        """The largest command (``swarm.max_acceleration``) must be flyable straight up: u/m + g <= T_max/m."""
        top = max_thrust_acceleration(quad_params(params.parameters)) - GRAVITY
        if not max_acceleration <= top:
            given = "unset (no bound)" if not np.isfinite(max_acceleration) else f"{max_acceleration:g} m/s^2"
            raise ScenarioError(
                "swarm.max_acceleration",
                f"{given} is beyond the thrust of RotorPy's {params.parameters!r} ({where}): "
                f"T_max/m - g = {top:.3g} m/s^2 at most",
            )

    @classmethod
    def columns(cls, params: RotorPyParams) -> dict[str, float]:
        p = quad_params(params.parameters)
        pos, direction = _geometry(p)
        cols = {
            "mass": p["mass"],
            **{k: p[k] for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")},
            **{k: p.get(k, 0.0) for k in ("c_Dx", "c_Dy", "c_Dz", "k_d", "k_z", "k_h", "k_flap")},
            "k_eta": p["k_eta"],
            "k_m": p["k_m"],
            "tau_m": p["tau_m"],
            "rotor_speed_min": p["rotor_speed_min"],
            "rotor_speed_max": p["rotor_speed_max"],
            # SE3Control's defaults where a set has none (quadrotor_control.py)
            "kp_att": p.get("kp_att", 310.0),
            "kd_att": p.get("kd_att", 57.0),
            "control_rate": params.control_rate,
            "aero": float(params.aero),
            "setpoint": _SETPOINTS[params.setpoint],
            "form": _FORMS[params.form],
            "set": float(PARAMETER_SETS.index(params.parameters)),
        }
        cols.update({f"r{i}{a}": pos[i, j] for i in range(4) for j, a in enumerate("xyz")})
        cols.update({f"dir{i}": direction[i] for i in range(4)})
        return cols

    @classmethod
    def rates(cls, a, v, s, wind, cols):
        """The engine's rates for these agents: the setpoint moves with the command; x and v are the
        body's, set at the end of each step (:meth:`Bodies.advance`), so their rates here are unused."""
        return (
            np.array(a, dtype=np.float64, copy=True),
            np.array(a, dtype=np.float64, copy=True),
            np.zeros(a.shape[:2], dtype=bool),
        )

    @classmethod
    def start(cls, B: int, cols: dict) -> Bodies:
        return Bodies(B, cols)


# -- the rigid body and its controller over arrays -------------------------------------------------


def _rotation(q: np.ndarray) -> np.ndarray:
    """(..., 3, 3) body-to-world rotations of quaternions (..., 4) [x, y, z, w] (normalised first, as
    scipy's ``Rotation.from_quat`` does)."""
    q = q / np.linalg.norm(q, axis=-1, keepdims=True)
    x, y, z, w = (q[..., i] for i in range(4))
    return np.stack(
        [
            np.stack([1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)], -1),
            np.stack([2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)], -1),
            np.stack([2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)], -1),
        ],
        -2,
    )


def _mv(M: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", M, v)


class Bodies:
    """RotorPy multirotors over arrays: state q (B, n, 4), w (B, n, 3), rotor speeds (B, n, 4); x and v
    are the engine's (its state at each step's start, so a fault or a gust that edits it is flown)."""

    def __init__(self, B: int, cols: dict):
        self.cols = {k: np.asarray(c, dtype=np.float64) for k, c in cols.items()}
        c = self.cols
        n = len(c["mass"])
        self.n = n
        for key in ("form", "control_rate"):  # one controller loop and one form drive every body here
            if n and np.ptp(c[key]) > 0:
                raise ScenarioError(
                    f"swarm.vehicle.{key}", "every rotorpy group of a scenario needs the same value, got several"
                )
        self.I = np.stack(
            [
                np.stack([c["Ixx"], c["Ixy"], c["Ixz"]], -1),
                np.stack([c["Ixy"], c["Iyy"], c["Iyz"]], -1),
                np.stack([c["Ixz"], c["Iyz"], c["Izz"]], -1),
            ],
            -2,
        )  # (n, 3, 3)
        self.I_inv = np.linalg.inv(self.I) if n else self.I
        self.r = np.stack([np.stack([c[f"r{i}{a}"] for a in "xyz"], -1) for i in range(4)], -2)  # (n, 4, 3)
        self.dirs = np.stack([c[f"dir{i}"] for i in range(4)], -1)  # (n, 4)
        # SE3Control's allocation: [thrust, moments] = f_to_TM f (quadrotor_control.py)
        k = c["k_m"] / c["k_eta"]
        f_to_TM = np.stack([np.ones((n, 4)), self.r[..., 1], -self.r[..., 0], k[:, None] * self.dirs], -2)
        self.TM_to_f = np.linalg.inv(f_to_TM) if n else f_to_TM
        hover = np.sqrt(c["mass"] * GRAVITY / (4 * c["k_eta"])) if n else np.zeros(0)
        self.q = np.zeros((B, n, 4))
        self.q[..., 3] = 1.0
        self.w = np.zeros((B, n, 3))
        self.rotor = np.broadcast_to(hover[None, :, None], (B, n, 4)).copy()
        self.limited = np.zeros((B, n), dtype=bool)
        self.loop = bool(n) and bool(c["form"].max() > 0.5)
        self._loop_objects: dict = {}

    # -- bookkeeping ---------------------------------------------------------------------------------

    def permuted(self, take: np.ndarray) -> Bodies:
        """These bodies with agent j the old agent take[j] (its parameters and its state)."""
        out = Bodies.__new__(Bodies)
        out.__dict__.update(self.__dict__)
        out.cols = {k: c[take] for k, c in self.cols.items()}
        for name in ("I", "I_inv", "r", "dirs", "TM_to_f"):
            setattr(out, name, getattr(self, name)[take])
        for name in ("q", "w", "rotor", "limited"):
            setattr(out, name, getattr(self, name)[:, take])
        return out

    # -- RotorPy's SE3Control.update over arrays -----------------------------------------------------

    def command(self, v: np.ndarray, v_des: np.ndarray, a_ff: np.ndarray) -> np.ndarray:
        """Commanded rotor speeds (B, n, 4), rad/s: SE3Control with zero position error (its flat
        output's x the vehicle's own), velocity ``v_des`` and acceleration ``a_ff``, yaw 0."""
        c = self.cols
        F_des = c["mass"][:, None] * (-KD_POS * (v - v_des) + a_ff + np.array([0.0, 0.0, GRAVITY]))
        R = _rotation(self.q)
        b3 = R[..., :, 2]
        u1 = np.einsum("...i,...i->...", F_des, b3)
        b3_des = F_des / np.linalg.norm(F_des, axis=-1, keepdims=True)
        c1 = np.broadcast_to(np.array([1.0, 0.0, 0.0]), b3_des.shape)
        b2_des = np.cross(b3_des, c1)
        b2_des /= np.linalg.norm(b2_des, axis=-1, keepdims=True)
        b1_des = np.cross(b2_des, b3_des)
        R_des = np.stack([b1_des, b2_des, b3_des], -1)
        S = 0.5 * (np.swapaxes(R_des, -1, -2) @ R - np.swapaxes(R, -1, -2) @ R_des)
        att_err = np.stack([-S[..., 1, 2], S[..., 0, 2], -S[..., 0, 1]], -1)
        w = self.w
        Iw = _mv(self.I, w)
        u2 = _mv(self.I, -c["kp_att"][:, None] * att_err - c["kd_att"][:, None] * w) + np.cross(w, Iw)
        TM = np.concatenate([u1[..., None], u2], -1)
        f = _mv(self.TM_to_f, TM) / c["k_eta"][:, None]
        return np.sign(f) * np.sqrt(np.abs(f))

    # -- RotorPy's Multirotor._s_dot_fn over arrays --------------------------------------------------

    def _rates(self, v, q, w, rotor, cmd, wind):
        c = self.cols
        R = _rotation(q)
        rotor_dot = (cmd - rotor) / c["tau_m"][:, None]
        x0, x1, x2, x3 = (q[..., i] for i in range(4))
        G = np.stack(
            [
                np.stack([x3, x2, -x1, -x0], -1),
                np.stack([-x2, x3, x0, -x1], -1),
                np.stack([x1, -x0, x3, -x2], -1),
            ],
            -2,
        )  # (..., 3, 4), quat_dot's
        q_dot = 0.5 * np.einsum("...ij,...i->...j", G, w)
        va = np.einsum("...ji,...j->...i", R, v - wind)  # body airspeed, R^T (v - w)
        local = va[..., None, :] + np.cross(w[..., None, :], self.r)  # (..., 4, 3) airspeed at each hub
        T = (c["k_eta"][:, None] * rotor**2)[..., None] * np.array([0.0, 0.0, 1.0])  # (..., 4, 3)
        aero = c["aero"][:, None] > 0.5
        drag = np.stack([c["c_Dx"], c["c_Dy"], c["c_Dz"]], -1)
        D = -np.linalg.norm(va, axis=-1, keepdims=True) * drag * va
        H = -rotor[..., None] * (np.stack([c["k_d"], c["k_d"], c["k_z"]], -1)[:, None, :] * local)
        flap = -(c["k_flap"][:, None] * rotor)[..., None] * np.cross(local, np.array([0.0, 0.0, 1.0]))
        lift = (c["k_h"][:, None] * (local[..., 0] ** 2 + local[..., 1] ** 2))[..., None] * np.array([0.0, 0.0, 1.0])
        D = np.where(aero, D, 0.0)
        H = np.where(aero[..., None], H, 0.0)
        flap = np.where(aero[..., None], flap, 0.0)
        T = T + np.where(aero[..., None], lift, 0.0)
        F_hub = T + H
        yaw = (self.dirs * c["k_m"][:, None] * rotor**2)[..., None] * np.array([0.0, 0.0, 1.0])
        F_body = F_hub.sum(-2) + D
        M_body = np.cross(self.r, F_hub).sum(-2) + (yaw + flap).sum(-2)
        v_dot = _mv(R, F_body) / c["mass"][:, None] - np.array([0.0, 0.0, GRAVITY])
        w_dot = _mv(self.I_inv, M_body - np.cross(w, _mv(self.I, w)))
        return v_dot, q_dot, w_dot, rotor_dot

    def _integrate(self, x, v, cmd, wind, h):
        """RK4 over h under constant commanded rotor speeds, then the quaternion renormalised."""
        y = (x, v, self.q, self.w, self.rotor)

        def f(s):
            vd, qd, wd, rd = self._rates(s[1], s[2], s[3], s[4], cmd, wind)
            return (s[1], vd, qd, wd, rd)

        k1 = f(y)
        k2 = f(tuple(a + 0.5 * h * b for a, b in zip(y, k1)))
        k3 = f(tuple(a + 0.5 * h * b for a, b in zip(y, k2)))
        k4 = f(tuple(a + h * b for a, b in zip(y, k3)))
        x, v, q, w, rotor = (a + h / 6 * (b1 + 2 * b2 + 2 * b3 + b4) for a, b1, b2, b3, b4 in zip(y, k1, k2, k3, k4))
        self.q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        self.w = w
        self.rotor = np.clip(rotor, self.cols["rotor_speed_min"][:, None], self.cols["rotor_speed_max"][:, None])
        return x, v

    def substeps(self, dt: float) -> int:
        return max(1, int(np.ceil(dt * float(self.cols["control_rate"].max()) - 1e-9)))

    def advance(self, x, v, s, a, wind, dt: float):
        """One engine step dt from positions x, velocities v and setpoints s (B, n, 3) under the held
        command a: the controller at each of its periods, the body under its rotor commands between.
        Returns the new (x, v)."""
        if self.n == 0:
            return x, v
        if self.loop:
            return self._advance_loop(x, v, s, a, wind, dt)
        wind = np.broadcast_to(wind, x.shape)
        accel = self.cols["setpoint"][:, None] > 0.5
        m = self.substeps(dt)
        h = dt / m
        lo, hi = self.cols["rotor_speed_min"][:, None], self.cols["rotor_speed_max"][:, None]
        limited = np.zeros(x.shape[:2], dtype=bool)
        for j in range(m):
            v_des = np.where(accel, v, s + (j * h) * a)  # the setpoint moves with the command within the step
            cmd = self.command(v, v_des, a)
            out = (cmd < lo) | (cmd > hi) | ~np.isfinite(cmd)
            limited |= out.any(-1)
            x, v = self._integrate(x, v, np.clip(cmd, lo, hi), wind, h)
        self.limited = limited
        return x, v

    # -- the loop form: RotorPy's own objects, one agent at a time ------------------------------------

    def _objects(self, set_index: int, aero: bool):
        key = (set_index, aero)
        if key not in self._loop_objects:
            from rotorpy.controllers.quadrotor_control import SE3Control
            from rotorpy.vehicles.multirotor import Multirotor as RotorPyMultirotor

            p = quad_params(PARAMETER_SETS[set_index])
            self._loop_objects[key] = (
                RotorPyMultirotor(p, control_abstraction="cmd_motor_speeds", aero=aero),
                SE3Control(p),
            )
        return self._loop_objects[key]

    def _advance_loop(self, x, v, s, a, wind, dt):
        c = self.cols
        wind = np.broadcast_to(wind, x.shape)
        m = self.substeps(dt)
        h = dt / m
        x, v = np.array(x), np.array(v)
        limited = np.zeros(x.shape[:2], dtype=bool)
        for b in range(x.shape[0]):
            for i in range(self.n):
                vehicle, control = self._objects(int(c["set"][i]), bool(c["aero"][i] > 0.5))
                state = {
                    "x": x[b, i].copy(),
                    "v": v[b, i].copy(),
                    "q": self.q[b, i].copy(),
                    "w": self.w[b, i].copy(),
                    "wind": wind[b, i].copy(),
                    "rotor_speeds": self.rotor[b, i].copy(),
                }
                for j in range(m):
                    v_des = state["v"] if c["setpoint"][i] > 0.5 else s[b, i] + (j * h) * a[b, i]
                    flat = {
                        "x": state["x"],
                        "x_dot": v_des,
                        "x_ddot": a[b, i],
                        "x_dddot": np.zeros(3),
                        "x_ddddot": np.zeros(3),
                        "yaw": 0.0,
                        "yaw_dot": 0.0,
                    }
                    cmd = control.update(j * h, state, flat)["cmd_motor_speeds"]
                    limited[b, i] |= bool(((cmd < c["rotor_speed_min"][i]) | (cmd > c["rotor_speed_max"][i])).any())
                    state = vehicle.step(state, {"cmd_motor_speeds": cmd}, h)
                    state["wind"] = wind[b, i].copy()
                x[b, i], v[b, i] = state["x"], state["v"]
                self.q[b, i], self.w[b, i], self.rotor[b, i] = state["q"], state["w"], state["rotor_speeds"]
        self.limited = limited
        return x, v
