"""The ``multirotor`` model fitted to RotorPy's step responses, per parameter set; then the models side by side.

python benchmarks/rotorpy_fit.py fit      ->  per RotorPy parameter set: the fitted tau, a_h,max, a_z,max
                                             and the fit's RMS velocity error (a Markdown table)
python benchmarks/rotorpy_fit.py compare [tau a_h a_z]  ->  Case I, Case II, head_on and formation_change with
                                             point_mass, multirotor (fitted to hummingbird) and rotorpy
                                             (hummingbird): t_c, d_min, violating pairs, effort
                                             (the fit's three numbers, else fitted first)

Step responses: a hovering vehicle whose velocity setpoint steps (no command after: s is constant),
RotorPy's SE3 controller and rigid body (``swarm.vehicle: rotorpy``, the numpy form, aero on) for
3 s at 500 Hz: horizontal steps of 0.5, 2, 5 and 10 m/s and vertical ones of +-1 and +-3 m/s. The
multirotor model (``swarmfield.dynamics.vehicles.multirotor``) is flown on the same steps with RK4 at
the same rate, and (tau, a_h,max, a_z,max) chosen by least squares on the velocity over all steps.
Its speed limits are left at the defaults (RotorPy has none but its thrust, which the steps do not reach).
"""

from __future__ import annotations

import sys

import numpy as np
from scipy.optimize import least_squares

from swarmfield import load_scenario, simulate
from swarmfield.dynamics.vehicles.multirotor import Multirotor, MultirotorParams
from swarmfield.dynamics.vehicles.rotorpy import PARAMETER_SETS, Bodies, RotorPy, RotorPyParams
from swarmfield.metrics.summary import summary

RATE = 500.0
DURATION = 3.0
STEPS = [(0.5, 0, 0), (2, 0, 0), (5, 0, 0), (10, 0, 0), (0, 0, 1), (0, 0, -1), (0, 0, 3), (0, 0, -3)]


def rotorpy_steps(parameters: str) -> np.ndarray:
    """(T, K, 3) RotorPy's velocity after each setpoint step K, sampled at RATE."""
    cols = RotorPy.columns(RotorPyParams(parameters=parameters, control_rate=RATE))
    K = len(STEPS)
    body = Bodies(1, {k: np.full(K, v) for k, v in cols.items()})
    x, v = np.zeros((1, K, 3)), np.zeros((1, K, 3))
    s = np.array(STEPS, dtype=np.float64)[None]
    out = [v[0].copy()]
    for _ in range(int(DURATION * RATE)):
        x, v = body.advance(x, v, s, np.zeros_like(s), np.zeros(3), 1 / RATE)
        out.append(v[0].copy())
    return np.array(out)


def multirotor_steps(tau: float, ah: float, az: float) -> np.ndarray:
    """(T, K, 3) the multirotor model's velocity after the same steps (RK4 at RATE)."""
    cols = {k: np.full(len(STEPS), val) for k, val in Multirotor.columns(
        MultirotorParams(tau=tau, max_horizontal_acceleration=ah, max_vertical_acceleration=az)
    ).items()}  # fmt: skip
    s = np.array(STEPS, dtype=np.float64)[None]
    a = np.zeros_like(s)
    v = np.zeros_like(s)
    h = 1 / RATE

    def f(v):
        return Multirotor.rates(a, v, s, 0.0, cols)[0]

    out = [v[0].copy()]
    for _ in range(int(DURATION * RATE)):
        k1 = f(v)
        k2 = f(v + 0.5 * h * k1)
        k3 = f(v + 0.5 * h * k2)
        k4 = f(v + h * k3)
        v = v + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        out.append(v[0].copy())
    return np.array(out)


def fit(parameters: str) -> tuple[np.ndarray, float, float]:
    """(tau, a_h,max, a_z,max), the fit's RMS velocity error and the worst step's peak error, m/s."""
    target = rotorpy_steps(parameters)
    res = least_squares(
        lambda p: (multirotor_steps(*p) - target).ravel(), x0=[0.3, 8.0, 5.0], bounds=([0.01, 0.5, 0.5], [3, 100, 100])
    )
    err = multirotor_steps(*res.x) - target
    return res.x, float(np.sqrt(np.mean(err**2))), float(np.abs(err).max())


def print_fit() -> dict[str, np.ndarray]:
    print("| parameter set | tau (s) | a_h,max (m/s^2) | a_z,max (m/s^2) | RMS error (m/s) | worst error (m/s) |")
    print("|---|---|---|---|---|---|")
    fitted = {}
    for name in PARAMETER_SETS:
        p, rms, worst = fit(name)
        fitted[name] = p
        print(f"| {name} | {p[0]:.3f} | {p[1]:.2f} | {p[2]:.2f} | {rms:.3f} | {worst:.2f} |", flush=True)
    return fitted


CASES = {
    "Case I": ("case1", []),
    "Case II": ("case2", []),
    "head_on": ("head_on", []),
    "formation_change": ("formation_change", []),
}


def compare(tau: float, ah: float, az: float) -> None:
    vehicles = {
        "point_mass": "swarm.vehicle=point_mass",
        "multirotor (fitted)": f"swarm.vehicle={{type: multirotor, tau: {tau:.4f}, max_horizontal_acceleration: {ah:.3f}, "
        f"max_vertical_acceleration: {az:.3f}}}",
        "rotorpy (hummingbird)": "swarm.vehicle={type: rotorpy, parameters: hummingbird}",
    }
    print("| case | vehicle | t_c (s) | d_min (m) | violating pairs | effort (mean per agent) |")
    print("|---|---|---|---|---|---|")
    for case, (name, sets) in CASES.items():
        for vehicle, vset in vehicles.items():
            s = summary(simulate(load_scenario(name, [*sets, vset]))).to_dict()
            tc = s.get("convergence_time")
            pairs = len(s["violating_pairs"] or [])
            effort = np.mean(s["control_effort"])
            print(
                f"| {case} | {vehicle} | {'-' if tc is None else f'{tc:.2f}'} | {s['min_distance']:.3f} | "
                f"{pairs} | {effort:.2f} |",
                flush=True,
            )


if __name__ == "__main__":
    what = sys.argv[1] if len(sys.argv) > 1 else "fit"
    if what == "fit":
        print_fit()
    elif len(sys.argv) == 5:
        compare(*(float(a) for a in sys.argv[2:5]))
    else:
        p, _, _ = fit("hummingbird")
        print(f"multirotor fitted to hummingbird: tau {p[0]:.3f} s, a_h {p[1]:.2f}, a_z {p[2]:.2f} m/s^2\n")
        compare(*p)
