"""``plot``'s figure is one a paper can print: each axis its quantity and unit, a log-spaced axis on
a log scale, points whose runs have no value (never converged) marked and named, the security
contour in the legend, and the legend over nothing (tests/figure_checks.py).

The dataset is written by hand (no run): rows in the schema a sweep writes.
"""

from __future__ import annotations

import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402
import yaml  # noqa: E402

from figure_checks import check, legend_colours  # noqa: E402
from swarmfield.studies.maps import draw_map, study_map  # noqa: E402

R, K = "swarm.formation.ring.radius", "controller.k"
GAINS = (1.0, 10.0, 100.0)  # evenly spaced in the logarithm
RADII = (5.0, 6.0, 7.0, 8.0)


def _dataset(folder: Path) -> Path:
    """Radii 5..8 m by gains 1, 10, 100: min_distance r/6 (unsafe below 6 m); with k = 1 no run converges."""
    from swarmfield.scenario.load import builtin_text
    from swarmfield.studies.dataset import schema, write_fragment

    folder.mkdir()
    kinds = {R: "float", K: "float"}
    sch = schema(kinds)
    for k in GAINS:
        rows = [
            {
                R: r,
                K: k,
                "run": f"r{r:g}-k{k:g}",
                "status": "ok",
                "min_distance": r / 6,
                "security_violation": r < 6,
                "convergence_time": None if k == 1.0 else 3.0 / np.log10(10 * k),
            }
            for r in RADII
        ]
        write_fragment(folder, f"k{k:g}", rows, sch, kinds)
    record = {
        "kind": "sweep",
        "name": "gains",
        "fingerprint": "0" * 64,
        "runs": len(GAINS) * len(RADII),
        "axes": [R, K],
        "base": yaml.safe_load(builtin_text("case1")),
    }
    (folder / "_study.json").write_text(json.dumps(record))
    return folder


@pytest.fixture
def dataset(tmp_path):
    return _dataset(tmp_path / "gains")


def test_a_heat_map_names_its_units_its_log_axis_its_empty_cells_and_its_contour(dataset):
    m = study_map(dataset, R, "convergence_time", y=K)
    assert m.y_log and not m.x_log
    assert m.no_value.sum() == len(RADII)  # the k = 1 row: no run converged
    fig = draw_map(m, "gains")
    check(fig)
    ax = fig.axes[0]
    assert ax.get_yscale() == "log"
    assert ax.get_xlabel().startswith("start radius (m")
    assert ax.get_ylabel().startswith("attractive gain k (1/s, log scale)")
    assert fig.axes[1].get_ylabel().startswith("convergence time t_c (s)")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert any(t.startswith("no value: every run never converged (4 of 12") for t in labels), labels
    plt.close(fig)

    m = study_map(dataset, R, "min_distance", y=K)
    fig = draw_map(m, "gains")
    check(fig)
    labels = [t.get_text() for t in fig.axes[0].get_legend().get_texts()]
    assert "security distance c = 1 m" in labels  # the contour drawn, and named
    assert (0.863, 0.078, 0.235) in legend_colours(fig)  # crimson
    plt.close(fig)


def test_a_curve_over_a_log_axis_marks_the_points_without_value(dataset):
    m = study_map(dataset, K, "convergence_time")
    assert m.x_log and m.no_value.tolist() == [True, False, False]
    fig = draw_map(m, "gains")
    check(fig)
    ax = fig.axes[0]
    assert ax.get_xscale() == "log"
    assert ax.get_ylabel().startswith("mean convergence time t_c (s)")
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "no value: every run never converged (1 of 3 points)" in labels
    plt.close(fig)


def test_the_interactive_map_says_the_same_units_and_scale(dataset):
    from swarmfield.view.study_figures import map_figure

    fig = map_figure(study_map(dataset, R, "convergence_time", y=K), "gains")
    assert fig.layout.yaxis.type == "log"
    assert fig.layout.xaxis.title.text.startswith("start radius (m)")
    assert fig.data[0].colorbar.title.text.startswith("convergence time t_c (s)")
