"""ms per agent-step of ``swarm.vehicle: rotorpy`` against ``multirotor``, at 5, 10^3 and 10^4 agents.

python benchmarks/rotorpy_timing.py  ->  a Markdown table: for each N, the whole run's time per step
and per agent-step with the multirotor model, the rotorpy one (numpy form) and, at 5 agents, the
loop form (RotorPy's own objects, one call per agent and control period), and the ratio.

The start: N agents at random in a square (density 1 per 25 m^2, at rest), the thesis law towards
(2, 0, 0) m/s, dt = 0.01 s (5 RotorPy control periods a step at its default 500 Hz), metrics on the
fly, agent 0 recorded; each case warmed up over 2 steps, then timed over ``steps`` steps.
"""

import sys
import time

from swarmfield import load_scenario, simulate

VEHICLES = {
    "multirotor": "swarm.vehicle=multirotor",
    "rotorpy": "swarm.vehicle=rotorpy",
    "rotorpy, loop form": "swarm.vehicle={type: rotorpy, form: loop}",
}


def per_step_ms(n: int, vehicle: str, steps: int) -> float:
    side = (25.0 * n) ** 0.5
    sets = [
        "swarm.positions=null",
        "swarm.velocities=null",
        f"swarm.formation={{random: {{count: {n}, size: [{side:.1f}, {side:.1f}, 0], min_separation: 2.0}}}}",
        "targets=[{velocity: [2, 0, 0]}]",
        "dt=0.01",
        "recording.agents=[0]",
        vehicle,
    ]
    simulate(load_scenario("case1", [*sets, "duration=0.02"]))  # compile, warm
    scn = load_scenario("case1", [*sets, f"duration={steps * 0.01:.2f}"])
    t = time.perf_counter()
    simulate(scn)
    return 1000 * (time.perf_counter() - t) / steps


sizes = [int(a) for a in sys.argv[1:]] or [5, 1000, 10000]
print("| N | vehicle | ms per step | us per agent-step | vs multirotor |")
print("|---|---|---|---|---|")
for n in sizes:
    steps = 50 if n <= 1000 else 10
    base = None
    for name, vset in VEHICLES.items():
        if name.endswith("loop form") and n > 5:
            continue  # one Python call per agent and control period: 10^3 agents would take minutes a step
        ms = per_step_ms(n, vset, steps)
        base = ms if base is None else base
        print(f"| {n} | {name} | {ms:.2f} | {1000 * ms / n:.1f} | {ms / base:.1f}x |", flush=True)
