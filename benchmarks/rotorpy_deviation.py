"""How far a RotorPy quadrotor flying the backup filter's own manoeuvre ends up from its plan.

python benchmarks/rotorpy_deviation.py [a ...]  ->  a Markdown table: per command bound a (m/s^2),
the largest and 99th-percentile distance between the realised path and the planned one over the
backup horizon, and, for the five worst vehicles, the lowest cosine of their tilt and the vertical
fraction v_z/|v| of their velocity when the plan began

Method: 200 hummingbirds (``Bodies``, the numpy form, aero on, acceleration setpoint, 500 Hz) fly a
history of piecewise-constant commands (a new one every 0.1-0.6 s, random direction with the vertical
part within 1/4, magnitude up to a; braking at a from the speed bound 10.5 m/s), then, at a random
instant between 1.5 and 3 s, the backup plan from their true state: brake at a against the planned
velocity until the plan stops (the filter's plan with a period of one step). The deviation is the
quantity the filter's margin must bound (docs/laws.md, "The vehicle's response"), measured directly
instead of composed from a lag, a tracking error and a jerk bound.
"""

from __future__ import annotations

import sys

import numpy as np

from swarmfield.dynamics.vehicles.rotorpy import Bodies, RotorPy, RotorPyParams, _rotation

RATE = 500.0
K = 200
V = 10.5


def deviation(a: float, parameters: str = "hummingbird", seed: int = 0, aero: bool = True):
    rng = np.random.default_rng(seed)
    h = 1 / RATE
    cols = RotorPy.columns(RotorPyParams(parameters=parameters, setpoint="acceleration", control_rate=RATE, aero=aero))
    body = Bodies(1, {k: np.full(K, v) for k, v in cols.items()})
    x, v, s, cmd = (np.zeros((1, K, 3)) for _ in range(4))
    next_change = np.full(K, 0.3)
    t0 = rng.uniform(1.5, 3.0, K)
    xp, vp = np.zeros((K, 3)), np.zeros((K, 3))
    worst, lowest, upward = np.zeros(K), np.ones(K), np.zeros(K)
    started = np.zeros(K, dtype=bool)
    for n in range(int(6.0 * RATE)):
        t = n * h
        speed = np.linalg.norm(v[0], axis=-1)
        go = (t >= t0) & ~started
        if go.any():
            xp[go], vp[go] = x[0, go], v[0, go]
            upward[go] = v[0, go, 2] / np.maximum(speed[go], 1e-9)
            started |= go
        brake = ~started & (speed >= V)
        cmd[0, brake] = -a * v[0, brake] / speed[brake, None]
        change = ~started & (t >= next_change) & ~brake
        if change.any():
            d = rng.normal(size=(int(change.sum()), 3))
            d[:, 2] *= 0.25
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            cmd[0, change] = d * rng.uniform(0, a, size=(int(change.sum()), 1))
            next_change[change] = t + rng.uniform(0.1, 0.6, size=int(change.sum()))
        planned = np.linalg.norm(vp, axis=-1)
        on = started & (planned > a * h)
        u = np.zeros((K, 3))
        u[on] = -a * vp[on] / planned[on, None]
        cmd[0, started] = u[started]
        x, v = body.advance(x, v, s, cmd, np.zeros(3), h)
        s = s + h * cmd
        xp[started] += h * vp[started] + 0.5 * h * h * u[started]
        vp[started] += h * u[started]
        worst[started] = np.maximum(worst[started], np.linalg.norm(x[0, started] - xp[started], axis=-1))
        lowest[started] = np.minimum(lowest[started], _rotation(body.q)[0, started, 2, 2])
    five = np.argsort(worst)[-5:][::-1]
    return float(worst.max()), float(np.percentile(worst, 99)), lowest[five], upward[five]


if __name__ == "__main__":
    bounds = [float(b) for b in sys.argv[1:]] or [10.0, 9.0, 8.0, 5.0]
    print("| a (m/s^2) | deviation max (m) | p99 (m) | worst five: lowest cos tilt | worst five: v_z/abs(v) at start |")
    print("|---|---|---|---|---|")
    for a in bounds:
        top, p99, tilt, up = deviation(a)
        print(
            f"| {a:g} | {top:.2f} | {p99:.2f} | {np.round(tilt, 2).tolist()} | {np.round(up, 2).tolist()} |", flush=True
        )
