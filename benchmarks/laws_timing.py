"""ms per step at 20,000 agents (the lattices_90 start, 60 steps, one evaluation per step)."""

import sys
import time

from swarmfield import load_scenario, simulate

only = sys.argv[1:]
cases = [
    ("thesis:sinusoidal (fused, one target)", ["controller.law=thesis", "targets=[{velocity: [5, 0, 0]}]"]),
    ("thesis:sinusoidal (numpy, per-group targets)", ["controller.law=thesis"]),
    ("thesis:sinusoidal + cbf (backup, 16 neighbours)", ["controller.law=thesis", "controller.safety=cbf"]),
    (
        "thesis:sinusoidal + cbf (braking form, 8 neighbours)",
        [
            "controller.law=thesis",
            "controller.safety=cbf",
            "controller.cbf.form=braking",
            "controller.cbf.neighbours=8",
        ],
    ),
    ("gradient_apf", ["controller.law=gradient_apf"]),
    ("gradient_apf + cbf (backup)", ["controller.law=gradient_apf", "controller.safety=cbf"]),
    ("olfati_saber", ["controller.law=olfati_saber"]),
    ("reynolds", ["controller.law=reynolds"]),
    ("orca", ["controller.law=orca"]),
    (
        "formation (lattice slots)",
        [
            "controller.law=formation",
            "targets=[]",
            "commands=[{velocity: [5, 0, 0], formation: {lattice: {shape: [200, 100], spacing: 4.0}}}]",
        ],
    ),
    (
        "formation (spacing)",
        ["controller.law=formation", "targets=[]", "commands=[{velocity: [5, 0, 0], formation: {spacing: 4.0}}]"],
    ),
]
for name, sets in cases:
    if only and not any(o in name for o in only):
        continue
    scn = load_scenario("lattices_90", sets + ["duration=0.5", "recording.agents=[0]"])
    simulate(scn)  # compile and warm
    scn = load_scenario("lattices_90", sets + ["duration=3.0", "recording.agents=[0]"])
    t = time.perf_counter()
    simulate(scn)
    el = time.perf_counter() - t
    print(f"| {name} | {1000 * el / 60:.1f} |", flush=True)
