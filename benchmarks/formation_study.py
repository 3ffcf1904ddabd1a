"""formation_change under variants: slot assignment, repulsion, the safety filter (docs/laws.md).

python benchmarks/formation_study.py  ->  a Markdown table of what each variant measured.
"""

import time

from swarmfield import load_scenario, simulate
from swarmfield.metrics.commands import command_response
from swarmfield.metrics.distances import min_distance

INDEX = ["commands.0.formation.assign=index", "commands.1.formation.assign=index"]
VARIANTS = [
    ("optimal assignment, gaussian repulsion (the built-in)", []),
    ("index assignment, gaussian repulsion", INDEX),
    ("optimal assignment, no repulsion", ["controller.repulsive=null"]),
    ("index assignment, no repulsion", INDEX + ["controller.repulsive=null"]),
    ("index assignment, no repulsion, safety filter", INDEX + ["controller.repulsive=null", "controller.safety=cbf"]),
    ("optimal assignment, gaussian repulsion, safety filter", ["controller.safety=cbf"]),
]
print(
    "| variant | lattice formed (s) | ring formed (s) | violating pairs (lattice / ring / waypoint) | "
    "least distance (m) | effort (m/s, lattice / ring / waypoint) | wall (s) |"
)
print("|---|---|---|---|---|---|---|")
for name, over in VARIANTS:
    t0 = time.perf_counter()
    res = simulate(load_scenario("formation_change", over))
    wall = time.perf_counter() - t0
    cr = command_response(res)
    fmt = lambda x: "-" if x is None else f"{x:.2f}"  # noqa: E731
    print(
        f"| {name} | {fmt(cr[0]['formation_time'])} | {fmt(cr[1]['formation_time'])} | "
        f"{' / '.join(str(len(c['violating_pairs'])) for c in cr)} | {min_distance(res).distance:.3f} | "
        f"{' / '.join(fmt(c['effort']) for c in cr)} | {wall:.1f} |",
        flush=True,
    )
