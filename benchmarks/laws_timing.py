"""ms per step at 20,000 agents (the lattices_90 start, 60 steps, one evaluation per step)."""
import time, numpy as np
from swarmfield.scenario import load_scenario
from swarmfield.simulator import simulate
rows = []
cases = [("thesis:sinusoidal (fused, one target)", ["controller.law=thesis", "targets=[{velocity: [5, 0, 0]}]"]),
         ("thesis:sinusoidal (numpy, per-group targets)", ["controller.law=thesis"]),
         ("thesis:sinusoidal + cbf", ["controller.law=thesis", "controller.safety=cbf"]),
         ("gradient_apf", ["controller.law=gradient_apf"]), ("gradient_apf + cbf", ["controller.law=gradient_apf", "controller.safety=cbf"]),
         ("olfati_saber", ["controller.law=olfati_saber"]), ("reynolds", ["controller.law=reynolds"]),
         ("orca", ["controller.law=orca"])]
for name, sets in cases:
    scn = load_scenario("lattices_90", sets + ["duration=0.5", "recording.agents=[0]"])
    simulate(scn)  # compile and warm
    scn = load_scenario("lattices_90", sets + ["duration=3.0", "recording.agents=[0]"])
    t = time.perf_counter(); simulate(scn); el = time.perf_counter() - t
    print(f"| {name} | {1000 * el / 60:.1f} |", flush=True)
