"""The run report's figure and tables without a browser (tests/view/test_reports_in_browser.py opens
them in one): a planar swarm in its plane, 3-D ticks in proportion to each axis, numbers a reader
can read, and a title that says what --set changed; the n_study figure's colours in its legend."""

from __future__ import annotations

import re

import pytest

from swarmfield.engine.run import simulate
from swarmfield.scenario.load import load_scenario
from swarmfield.view.html import SCENE_TICKS, metrics_table, report_title, run_figure, run_report
from swarmfield.view.plots import FAMILY_COLOURS
from swarmfield.view.study_figures import n_study_figure


def test_a_planar_swarm_is_drawn_in_its_plane_and_a_3d_one_with_ticks_for_each_axis():
    flat = run_figure(simulate(load_scenario("case1", ["duration=0.2"])))
    assert "scene" not in flat.layout.to_plotly_json()  # no 3-D box around a plane
    assert flat.data[0].type == "scatter" and flat.layout.yaxis.scaleanchor == "x"
    sets = ["duration=0.05", "swarm.formation.random.count=24", "swarm.formation.random.size=[60,60,6]"]
    deep = run_figure(simulate(load_scenario("dense_random", sets)))
    scene = deep.layout.scene
    for a in "xyz":
        ratio = scene.aspectratio[a]
        assert 2 <= scene[f"{a}axis"].nticks <= max(2, round(SCENE_TICKS * ratio)), (a, ratio)
    assert scene.zaxis.nticks == 2 and scene.xaxis.nticks >= 6  # the thin z axis: two labels, not seven


def test_the_metrics_table_prints_numbers_to_four_digits_and_keeps_them_exact():
    html = metrics_table({"convergence_time": 2.1550000000000002, "min_distance": 0.72151234, "n": 5, "t": None})
    cells = dict(re.findall(r"<th>(\w+)</th><td[^>]*>([^<]*)</td>", html))
    assert cells == {"convergence_time": "2.155", "min_distance": "0.7215", "n": "5", "t": "none"}
    assert "data-value='2.1550000000000002'" in html  # the exact value, as metrics.json holds it


@pytest.mark.parametrize(
    "sets, words",
    [
        ([], None),
        (["controller.law=reynolds"], "controller.law=reynolds"),
        (["controller.repulsive.type=gaussian"], "gaussian"),
    ],
)
def test_the_title_says_what_set_changed(sets, words):
    scn = load_scenario("obstacles", sets + ["duration=0.1"])
    title = report_title(scn, sets)
    assert title == "obstacles" if words is None else title.startswith("obstacles with ") and words in title
    page = run_report(None, {"complete": True}, scn, tuple(sets))
    assert f"<h1 id='title'>{title}</h1>" in page and f"<title>swarmfield: {title}</title>" in page


def test_the_interactive_n_study_draws_each_family_in_its_png_colour_and_every_colour_in_the_legend():
    study = {
        pot: [{"n": n, "t_c": 1.0 + n, "r_min": 7.0 + n} for n in (2, 3, 5)] for pot in FAMILY_COLOURS if pot != "none"
    }
    fig = n_study_figure(study)
    legend = {t.line.color for t in fig.data if t.showlegend is not False}
    for trace in fig.data:
        assert trace.line.color in legend, trace.name
        if trace.name in FAMILY_COLOURS:
            assert trace.line.color == trace.marker.color == FAMILY_COLOURS[trace.name]


def test_a_law_that_reads_no_potential_is_not_described_by_one():
    from swarmfield.scenario.load import load_scenario
    from swarmfield.view.html import law_line

    assert law_line(load_scenario("case1", ["controller.law=reynolds"])) == "law reynolds"
    assert "repulsive sinusoidal" in law_line(load_scenario("case1"))


def test_the_figures_of_a_run_folder_say_what_set_changed_shortened(tmp_path, monkeypatch):
    from swarmfield.cli import main
    from swarmfield.view import plots

    labels = []
    standard = plots.standard_figures

    def spy(result, label=""):
        labels.append(label)
        return standard(result, label)

    monkeypatch.setattr(plots, "standard_figures", spy)
    sets = ["duration=0.1", "controller.repulsive.type=gaussian", "controller.k=4.5", "swarm.security_distance=1.2"]
    assert main(["run", "case1", *(a for s in sets for a in ("--set", s)), "--out", str(tmp_path / "o")]) == 0
    (label,) = labels
    assert label.startswith("case1 with duration=0.1, ") and len(label) <= 60
    assert label.endswith(" ...")
