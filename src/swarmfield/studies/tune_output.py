"""What a tune writes in its folder from its trials: ``trials.parquet``, ``best.yaml`` (a ready
scenario with the best feasible parameters), ``history.png`` and, with several objectives,
``pareto.png``."""

from __future__ import annotations

import copy
from pathlib import Path

import numpy as np

from swarmfield.errors import one_line
from swarmfield.scenario.load import load_scenario, scenario_to_yaml
from swarmfield.view.plots import save

__all__ = ["is_feasible", "trial_dict", "write_trials", "write_best", "write_figures"]


def is_feasible(trial) -> bool:
    return all(c <= 0 for c in trial.user_attrs.get("constraint_values", [0.0]))


def trial_dict(t, spec) -> dict:
    return {
        "number": t.number,
        "params": dict(t.params),
        "values": None if t.values is None else [float(v) for v in t.values],
        "objectives": [o.metric for o in spec.objectives],
        "constraints": dict(zip(spec.constraints, t.user_attrs.get("constraint_values", []))),
        "feasible": is_feasible(t),
    }


def write_trials(path: Path, trials, spec) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    cols: dict[str, list] = {"number": [], "state": [], "feasible": [], "runs": [], "failed": []}
    for k in spec.parameters:
        cols[k] = []
    for o in spec.objectives:
        cols[f"{o.metric} ({o.aggregate})"] = []
    for c in spec.constraints:
        cols[c] = []
    for t in trials:
        cols["number"].append(t.number)
        cols["state"].append(t.state.name)
        cols["feasible"].append(is_feasible(t) if t.values is not None else None)
        cols["runs"].append(t.user_attrs.get("runs"))
        cols["failed"].append(t.user_attrs.get("failed"))
        for k in spec.parameters:
            v = t.params.get(k)
            cols[k].append(None if v is None else str(v) if spec.parameters[k].choices is not None else float(v))
        for i, o in enumerate(spec.objectives):
            cols[f"{o.metric} ({o.aggregate})"].append(None if t.values is None else float(t.values[i]))
        values = t.user_attrs.get("constraint_values", []) if t.values is not None else []
        for i, c in enumerate(spec.constraints):
            cols[c].append(float(values[i]) if i < len(values) else None)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(pa.table(cols), tmp)
    tmp.replace(path)


def write_best(path: Path, plan, spec, best: dict, baseline: dict) -> None:
    scn = load_scenario(copy.deepcopy(plan.base), values=best["params"])
    objectives = ", ".join(
        f"{o.metric} ({o.aggregate}) {v:.6g}" + ("" if "values" not in baseline else f" (study's own: {b:.6g})")
        for o, v, b in zip(spec.objectives, best["values"], baseline.get("values", best["values"]))
    )
    head = [
        f"# The best feasible parameters of swarmfield tune, trial {best['number']}: {objectives}.",
        "# Constraints: " + (", ".join(spec.constraints) or "none") + " (every run of the study satisfies them).",
        "# Parameters: " + ", ".join(f"{k} = {v!r}" for k, v in best["params"].items()),
    ]
    tmp = path.with_suffix(".yaml.tmp")
    # each comment one line whatever the study's text holds: the file must stay a scenario that parses
    tmp.write_text("\n".join(one_line(h, 2000) for h in head) + "\n" + scenario_to_yaml(scn))
    tmp.replace(path)


def write_figures(out: Path, complete, spec, baseline: dict) -> None:
    import matplotlib.pyplot as plt

    if not complete:
        return
    obj = spec.objectives[0]
    fig, ax = plt.subplots(figsize=(7, 4))
    n = [t.number for t in complete]
    v = [t.values[0] for t in complete]
    ok = [is_feasible(t) for t in complete]
    ax.scatter([a for a, f in zip(n, ok) if f], [b for b, f in zip(v, ok) if f], s=14, label="feasible trial")
    ax.scatter(
        [a for a, f in zip(n, ok) if not f],
        [b for b, f in zip(v, ok) if not f],
        s=14,
        marker="x",
        c="grey",
        label="infeasible trial",
    )
    best, line = None, []
    for t, f in zip(complete, ok):
        if f and (best is None or (t.values[0] < best if obj.direction == "minimize" else t.values[0] > best)):
            best = t.values[0]
        line.append(np.nan if best is None else best)
    ax.step(n, line, where="post", c="crimson", label="best feasible so far")
    if "values" in baseline:
        ax.axhline(baseline["values"][0], ls=":", c="k", label="the study's own scenario")
    ax.set_xlabel("trial")
    ax.set_ylabel(f"{obj.metric} ({obj.aggregate})")
    ax.legend(fontsize=8)
    ax.set_title("Optimisation history")
    fig.tight_layout()
    save(fig, out / "history.png")
    if len(spec.objectives) > 1:
        a, b = spec.objectives[0], spec.objectives[1]
        fig, ax = plt.subplots(figsize=(6, 5))
        xs = np.array([t.values[0] for t in complete])
        ys = np.array([t.values[1] for t in complete])
        ok = np.array(ok)
        ax.scatter(xs[~ok], ys[~ok], marker="x", c="grey", s=14, label="infeasible")
        ax.scatter(xs[ok], ys[ok], s=14, label="feasible")
        front = _front(xs[ok], ys[ok], a.direction, b.direction)
        if len(front):
            ax.plot(*front.T, "o-", c="crimson", ms=4, label="Pareto front (feasible)")
        ax.set_xlabel(f"{a.metric} ({a.aggregate}, {a.direction})")
        ax.set_ylabel(f"{b.metric} ({b.aggregate}, {b.direction})")
        ax.legend(fontsize=8)
        fig.tight_layout()
        save(fig, out / "pareto.png")


def _front(x: np.ndarray, y: np.ndarray, dx: str, dy: str) -> np.ndarray:
    """The non-dominated points of (x, y) under the two directions, sorted by x."""
    sx, sy = (1 if dx == "minimize" else -1), (1 if dy == "minimize" else -1)
    pts = [(a, b) for a, b in zip(x, y)]
    keep = [p for p in pts if not any((sx * q[0] <= sx * p[0] and sy * q[1] <= sy * p[1]) and q != p for q in pts)]
    return np.array(sorted(set(keep)))
