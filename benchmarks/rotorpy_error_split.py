"""The tracking error of RotorPy's acceleration setpoint split into a constant and a drag part, and
the lag's cost per unit change of command.

python benchmarks/rotorpy_error_split.py [parameter set ...]  ->  per set (default hummingbird): e_0
and k of the settled error's envelope e_0 + k |v| (m/s^2, 1/s), and lambda (s), the error above that
envelope integrated after a change of command and divided by the change (its largest and 99th
percentile over changes of more than a/4)

Method as benchmarks/rotorpy_bounds.py (200 vehicles, aero on, 500 Hz, piecewise-constant commands
of up to a, braking from 10 m/s): the settled samples are those 0.4 s or more after a change; k is
the slope of a line through the largest error in each of 12 speed bins, e_0 the largest error less
k |v|. lambda is the velocity error each m/s^2 of change costs beyond the envelope (docs/laws.md).
"""

from __future__ import annotations

import sys

import numpy as np

from swarmfield.dynamics.vehicles.rotorpy import (
    GRAVITY,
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


def measure(parameters, setpoint="acceleration", seed=0, aero=True):
    rng = np.random.default_rng(seed)
    a = min(10.0, 0.5 * (max_thrust_acceleration(quad_params(parameters)) - GRAVITY))
    cols = RotorPy.columns(RotorPyParams(parameters=parameters, setpoint=setpoint, control_rate=RATE, aero=aero))
    body = Bodies(1, {k: np.full(K, v) for k, v in cols.items()})
    h = 1 / RATE
    x = np.zeros((1, K, 3))
    v = np.zeros((1, K, 3))
    s = np.zeros((1, K, 3))
    cmd = np.zeros((1, K, 3))
    nxt = np.full(K, 0.5)
    since = np.zeros(K)
    braking = np.zeros(K, bool)
    seg = np.zeros(K, int)
    jump = np.zeros(K)
    E = []
    A = []
    S = []
    G = []
    J = []
    for n in range(int((DURATION + 0.5) * RATE)):
        t = n * h
        sp = np.linalg.norm(v[0], axis=-1)
        start = (sp >= V) & ~braking
        stop = braking & (sp < V / 2)
        braking = (braking | start) & ~stop
        old = cmd.copy()
        if start.any():
            cmd[0, start] = -a * v[0, start] / sp[start, None]
            since[start] = 0
        ch = ((t >= nxt) & ~braking) | stop
        if ch.any():
            d = rng.normal(size=(int(ch.sum()), 3))
            d[:, 2] *= 0.25
            d /= np.linalg.norm(d, axis=1, keepdims=True)
            cmd[0, ch] = d * rng.uniform(0, a, size=(int(ch.sum()), 1))
            nxt[ch] = t + rng.uniform(0.1, 0.6, size=int(ch.sum()))
            since[ch] = 0
        new = start | ch
        seg[new] += 1
        jump[new] = np.linalg.norm(cmd[0, new] - old[0, new], axis=-1)
        vb = v.copy()
        x, v = body.advance(x, v, s, cmd, np.zeros(3), h)
        s = s + h * cmd
        ar = (v - vb) / h
        if t >= 0.5:
            E.append(np.linalg.norm(ar - cmd, axis=-1)[0])
            A.append(since.copy())
            S.append(np.linalg.norm(vb[0], axis=-1))
            G.append(seg.copy() + 1000 * np.arange(K))
            J.append(jump.copy())
        since += h
    E, A, S, G, Jm = (np.concatenate(q) for q in (E, A, S, G, J))
    settled = A >= 0.4
    # envelope e0 + k|v| over settled samples: bins of speed, line through bin maxima
    bins = np.linspace(0, S.max(), 12)
    idx = np.digitize(S[settled], bins)
    mx = [(S[settled][idx == b].mean(), E[settled][idx == b].max()) for b in np.unique(idx) if (idx == b).sum() > 50]
    sx, ey = np.array(mx).T
    k = max(0.0, np.polyfit(sx, ey, 1)[0])
    e0 = float((E[settled] - k * S[settled]).max())
    r = np.maximum(E - e0 - k * S, 0)
    ug, inv = np.unique(G, return_inverse=True)
    impulse = np.bincount(inv, weights=r) / RATE
    jj = np.bincount(inv, weights=Jm) / np.bincount(inv)
    ok = jj > 0.25 * a
    lam = float((impulse[ok] / jj[ok]).max())
    lam99 = float(np.percentile(impulse[ok] / jj[ok], 99))
    # carry: impulse where jump small
    return dict(
        a=a,
        e0=e0,
        k=k,
        lam=lam,
        lam99=lam99,
        Imax_small=float(impulse[~ok].max()) if (~ok).any() else 0,
        Emax=float(E.max()),
    )


if __name__ == "__main__":
    for p in sys.argv[1:] or ["hummingbird"]:
        print(p, measure(p), flush=True)
