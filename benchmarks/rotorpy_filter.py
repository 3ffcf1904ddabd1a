"""The backup safety filter on RotorPy's quadrotors: Case I from 6 to 8 m and head_on.

python benchmarks/rotorpy_filter.py [case ...] [vehicle=NAME ...] [-- SET ...]  ->  a Markdown table: per case and vehicle, d_min,
violating pairs, t_c, the samples filtered, and the realised acceleration's error against the
command (the 99th percentile and the largest |dv/dt - a_c| over the record, m/s^2)

Each case with ``controller.safety: cbf`` (the backup form, the command held over each step); the
vehicles: point_mass (the filter's own model), rotorpy (hummingbird, velocity setpoint),
rotorpy with ``setpoint: acceleration``, and that without RotorPy's aerodynamics (``aero: false``). Extra ``--set`` values after ``--``.
"""

import sys

import numpy as np

from swarmfield import load_scenario, simulate
from swarmfield.metrics.summary import summary

CASES = {
    "Case I, 6 m": ("case1", ["swarm.formation.ring.radius=6.0", "dt=0.002"]),
    "Case I, 6.5 m": ("case1", ["swarm.formation.ring.radius=6.5", "dt=0.002"]),
    "Case I, 7 m": ("case1", ["swarm.formation.ring.radius=7.0", "dt=0.002"]),
    "Case I, 8 m": ("case1", ["dt=0.002"]),
    "head_on": ("head_on", []),
}
VEHICLES = {
    "point_mass": "swarm.vehicle=point_mass",
    "rotorpy": "swarm.vehicle={type: rotorpy}",
    "rotorpy, acceleration": "swarm.vehicle={type: rotorpy, setpoint: acceleration}",
    "rotorpy, acceleration, aero off": "swarm.vehicle={type: rotorpy, setpoint: acceleration, aero: false}",
}

args = sys.argv[1:]
extra = args[args.index("--") + 1 :] if "--" in args else []
only = args[: args.index("--")] if "--" in args else args
vehicles = [o.split("=", 1)[1] for o in only if o.startswith("vehicle=")]
only = [o for o in only if not o.startswith("vehicle=")]
print("| case | vehicle | d_min (m) | violating pairs | t_c (s) | filtered samples | error p99 / max (m/s^2) |")
print("|---|---|---|---|---|---|---|")
for case, (name, sets) in CASES.items():
    if only and not any(o in case for o in only):
        continue
    for vehicle, vset in VEHICLES.items():
        if vehicles and vehicle not in vehicles:
            continue
        res = simulate(load_scenario(name, [*sets, "controller.safety=cbf", vset, *extra]))
        s = summary(res)
        real = np.diff(res.velocities, axis=0) / np.diff(res.t)[:, None, None]
        err = np.linalg.norm(real - res.acceleration[:-1], axis=-1)
        tc = "-" if s.convergence_time is None else f"{s.convergence_time:.2f}"
        print(
            f"| {case} | {vehicle} | {s.min_distance:.3f} | {len(s.violating_pairs or [])} | {tc} | "
            f"{int(res.filtered.sum())} | {np.percentile(err, 99):.2f} / {err.max():.2f} |",
            flush=True,
        )
