"""What the swept distances (swarmfield.metrics.swept) cost: runs timed with and without the metric.

Usage: ``python benchmarks/swept_cost.py with`` and ``python benchmarks/swept_cost.py without``
(separate processes, so that the registry holds the metric or not from the start). Prints the best
of two runs after a warm-up for each case (docs/benchmarks.md, "Distances between samples").
"""

from __future__ import annotations

import sys
import time

from swarmfield import load_scenario, simulate
from swarmfield.metrics.summary import summary
from swarmfield.registry import METRICS

CASES = {
    "case1, 5 agents, 6,000 steps, whole record": ("case1", []),
    "head_on, 200 agents, 14,000 steps, on the fly": ("head_on", ["recording.every=100"]),
    "lattice, 10^4 agents, 200 steps, on the fly": (
        "case1",
        [
            "swarm.formation={lattice: {shape: [100, 100], spacing: 3.0}}",
            "duration=0.2",
            "recording.every=100",
            "recording.agents=[0]",
        ],
    ),
}


def main(which: str) -> None:
    if which not in ("with", "without"):
        raise SystemExit("usage: python benchmarks/swept_cost.py with|without")
    if which == "without":
        METRICS.unregister("swept_approach")
    for label, (name, over) in CASES.items():
        scn = load_scenario(name, over)
        summary(simulate(scn))  # warm-up: compile
        times = []
        for _ in range(2):
            start = time.perf_counter()
            summary(simulate(scn))
            times.append(time.perf_counter() - start)
        print(f"{which:8s} {label}: {min(times):.2f} s")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "")
