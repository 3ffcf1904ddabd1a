"""ms per step at 20,000 agents with vehicle models and gusts: the compiled plant against the numpy forms.

python benchmarks/vehicles_timing.py  ->  a Markdown table, one row per (law, vehicle), with the same
run's time on the numpy forms of the vehicles (``vehicle_rates_reference``, ``project_envelope_reference``)
and, for the thesis law, on the numpy law as it ran before the fused path took vehicles
(``controller.engine: reference`` on the cell list, with the numpy vehicles).

The lattices_90 start (20,000 agents, dt = 0.05 s), 60 RK4 steps timed after a 10-step warm-up run,
metrics on the fly, agent 0 recorded. The wind: 1 m/s along y with gusts of 0.5 m/s per axis.
"""

import sys
import time

import swarmfield.dynamics.vehicles.base as base
import swarmfield.engine.plant as plant
from swarmfield import load_scenario, simulate

WIND = "wind={velocity: [0, 1, 0], gusts: {intensity: [0.5, 0.5, 0.5], time_constant: [2, 2, 2]}}"
VEHICLES = {
    "multirotor": "swarm.vehicle={type: multirotor, max_horizontal_speed: 8}",
    "fixed_wing": "swarm.vehicle={type: fixed_wing, min_airspeed: 3, max_airspeed: 8, max_climb_rate: 1}",
}
LAWS = {
    "thesis": ["controller.law=thesis", "targets=[{velocity: [5, 0, 0]}]"],
    "olfati_saber": ["controller.law=olfati_saber"],
}


def per_step_ms(sets: list[str]) -> float:
    simulate(load_scenario("lattices_90", sets + ["duration=0.5", "recording.agents=[0]"]))  # compile, warm
    scn = load_scenario("lattices_90", sets + ["duration=3.0", "recording.agents=[0]"])
    t = time.perf_counter()
    simulate(scn)
    return 1000 * (time.perf_counter() - t) / 60


def numpy_vehicles(on: bool) -> None:
    """The plant's vehicle stage on the numpy forms (``on``) or the compiled kernels."""
    plant.vehicle_rates = base.vehicle_rates_reference if on else base.vehicle_rates
    plant.project_envelope = base.project_envelope_reference if on else base.project_envelope


only = sys.argv[1:]
# the same runs with point masses in still air: what the plant adds to a step
for law, law_sets in LAWS.items():
    if not only or law in only:
        print(f"point masses, still air, {law}: {per_step_ms(law_sets):.1f} ms/step", flush=True)
print("| law | vehicle | compiled plant (ms/step) | numpy plant (ms/step) | ratio | numpy law and plant (ms/step) |")
print("|---|---|---|---|---|---|")
for law, law_sets in LAWS.items():
    for vehicle, vehicle_set in VEHICLES.items():
        if only and law not in only and vehicle not in only:
            continue
        sets = [*law_sets, vehicle_set, WIND]
        numpy_vehicles(False)
        fast = per_step_ms(sets)
        numpy_vehicles(True)
        slow = per_step_ms(sets)
        # what engine auto ran before the fused path took vehicles: the numpy law on the cell list
        before = (
            per_step_ms([*sets, "controller.engine=reference", "controller.neighbour_search=cell_list"])
            if law == "thesis"
            else None
        )
        numpy_vehicles(False)
        old = "" if before is None else f"{before:.1f}"
        print(f"| {law} | {vehicle} | {fast:.1f} | {slow:.1f} | {slow / fast:.2f}x | {old} |", flush=True)
