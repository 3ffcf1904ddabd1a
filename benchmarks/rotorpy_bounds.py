"""The vehicle-response bounds of the safety filter, measured on RotorPy's parameter sets.

python benchmarks/rotorpy_bounds.py  ->  per parameter set and setpoint mode: the jerk bound J
(m/s^3), the settling time t_d to within e_a of a new command, the tracking error e_a after it
(m/s^2), and the settling time a full reversal 2a/J takes (a Markdown table)

Method: 200 vehicles at once (``Bodies``, the numpy form, aero on, 500 Hz), each under a piecewise
constant command, a new one every 0.1-0.6 s (uniform), each a random direction (vertical part
within 1/4) of magnitude up to a (uniform), and braking at a (-a v/|v|, the filter's backup) from
the instant the speed reaches V = 10 m/s (the thesis cases' speed) until it is under V/2; a is the
command bound the filter is given (half the thrust margin T_max/m - g, at most 10 m/s^2). The realised acceleration
is the velocity's difference over each 2 ms period. Over 6 s (after 0.5 s of hover):

- J: the largest |a_real(t + h) - a_real(t)| / h (the realised jerk);
- t_d: the smallest time after a change of command from which on every error is within the 99th
  percentile of the errors 0.4 s or more after a change (the settled error), or the largest error
  found that late if it is larger; e_a: the largest |a_real - a_c| at least t_d after a change. The filter's declared form takes e_a and J (docs/laws.md, "The vehicle's response").
"""

from __future__ import annotations

import numpy as np

from swarmfield.dynamics.vehicles.rotorpy import (
    GRAVITY,
    PARAMETER_SETS,
    Bodies,
    RotorPy,
    RotorPyParams,
    max_thrust_acceleration,
    quad_params,
)

RATE = 500.0
K = 200
DURATION = 6.0
V = 10.0


def measure(parameters: str, setpoint: str, seed: int = 0, a: float | None = None, aero: bool = True):
    rng = np.random.default_rng(seed)
    if a is None:
        a = min(10.0, 0.5 * (max_thrust_acceleration(quad_params(parameters)) - GRAVITY))
    cols = RotorPy.columns(RotorPyParams(parameters=parameters, setpoint=setpoint, control_rate=RATE, aero=aero))
    body = Bodies(1, {k: np.full(K, v) for k, v in cols.items()})
    h = 1 / RATE
    x = np.zeros((1, K, 3))
    v = np.zeros((1, K, 3))
    s = np.zeros((1, K, 3))
    cmd = np.zeros((1, K, 3))
    next_change = np.full(K, 0.5)
    since = np.zeros(K)
    braking = np.zeros(K, dtype=bool)
    errs, ages, jerks = [], [], []
    a_prev = None
    for n in range(int((DURATION + 0.5) * RATE)):
        t = n * h
        speed = np.linalg.norm(v[0], axis=-1)
        start = (speed >= V) & ~braking
        stop = braking & (speed < V / 2)
        braking = (braking | start) & ~stop
        if start.any():
            cmd[0, start] = -a * v[0, start] / speed[start, None]
            since[start] = 0.0
        change = ((t >= next_change) & ~braking) | stop
        if change.any():
            d = rng.normal(size=(int(change.sum()), 3))
            d[:, 2] *= 0.25
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            cmd[0, change] = d * rng.uniform(0, a, size=(int(change.sum()), 1))
            next_change[change] = t + rng.uniform(0.1, 0.6, size=int(change.sum()))
            since[change] = 0.0
        v_before = v.copy()
        x, v = body.advance(x, v, s, cmd, np.zeros(3), h)
        s = s + h * cmd
        a_real = (v - v_before) / h
        if t >= 0.5:
            errs.append(np.linalg.norm(a_real - cmd, axis=-1)[0])
            ages.append(since.copy())
            if a_prev is not None:
                jerks.append(np.linalg.norm(a_real - a_prev, axis=-1)[0] / h)
        a_prev = a_real
        since += h
    errs, ages = np.concatenate(errs), np.concatenate(ages)
    J = float(np.max(np.concatenate(jerks)))
    settled = errs[ages >= 0.4]
    level = np.percentile(settled, 99)
    # t_d: the first age after which every error stays within the settled 99th percentile
    grid = np.arange(0.0, 0.4, h)
    over = [errs[(ages >= g)].max() for g in grid]
    t_d = next((g for g, o in zip(grid, over) if o <= max(level, over[-1])), grid[-1])
    e_a = float(errs[ages >= t_d].max())
    return a, J, float(t_d), e_a


if __name__ == "__main__":
    print("| parameter set | setpoint | a (m/s^2) | J (m/s^3) | t_d (s) | e_a after t_d (m/s^2) | 2a/J (s) |")
    print("|---|---|---|---|---|---|---|")
    for name in PARAMETER_SETS:
        for mode in ("velocity", "acceleration"):
            a, J, t_d, e_a = measure(name, mode)
            print(f"| {name} | {mode} | {a:.2f} | {J:.0f} | {t_d:.3f} | {e_a:.2f} | {2 * a / J:.3f} |", flush=True)
