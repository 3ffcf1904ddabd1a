"""Each kind of HTML report in a real headless Chromium: no console errors, the expected traces,
the slider moves the frame, and the tables show the numbers the files hold."""

from __future__ import annotations

import json

import pytest

from browser import Page, check_metrics_readable, drag_slider, metrics_table, run_traces, run_view
from swarmfield.cli import main


@pytest.mark.heavy
def test_run_report(browser, tmp_path):
    out = tmp_path / "c1"
    argv = ["run", "obstacles", "--set", "duration=1", "--set", "controller.repulsive.type=gaussian"]
    assert main([*argv, "--out", str(out), "--quiet"]) == 0
    page = Page(browser, out / "report.html")
    assert page.traces() == {"run": run_traces(2, thesis=True, obstacles=True)}
    moved = drag_slider(page, "run", 0.75)
    assert moved["active"] > 0 and moved["after"] != moved["before"]
    cursor = page.evaluate("() => document.getElementById('run')._fullData.filter(d => d.name === 'time')[0].x[0]")
    assert cursor > 0.5  # the time plots' cursor moved with the slider
    metrics = json.loads((out / "metrics.json").read_text())
    shown = metrics_table(page)
    assert shown and all(shown[k] == metrics[k] for k in shown)
    assert set(shown) == {k for k in metrics if k in shown} and "convergence_time" in shown
    assert page.evaluate("() => document.getElementById('scenario').textContent").startswith("name: obstacles")
    # the title says what --set changed: this is not the scenario's own (sinusoidal) run
    title = page.evaluate("() => document.getElementById('title').textContent")
    assert title.startswith("obstacles with ") and "controller.repulsive.type=gaussian" in title
    assert "repulsive gaussian" in page.evaluate("() => document.getElementById('law').textContent")
    assert page.evaluate("() => document.title").startswith("swarmfield: obstacles with ")
    check_metrics_readable(page, metrics)
    view = run_view(page, "run")  # two agents in the plane z = 0: a 2-D view, a metre as long on both axes
    assert view["dims"] == 2 and view["anchor"] == "x"
    assert view["x"][0] < -7 and view["x"][1] > 7 and view["y"][0] < 0 and view["y"][1] > 1
    assert page.errors == []
    page.close()


@pytest.mark.heavy
def test_a_3d_run_report_has_as_many_ticks_as_each_axis_has_room_for(browser, tmp_path):
    out = tmp_path / "d"
    sets = ["duration=0.2", "swarm.formation.random.count=24", "swarm.formation.random.size=[60,60,6]"]
    assert main(["run", "dense_random", *[a for s in sets for a in ("--set", s)], "--out", str(out), "--quiet"]) == 0
    page = Page(browser, out / "report.html")
    view = run_view(page, "run")
    assert view["dims"] == 3
    for n, ratio in zip(view["nticks"], view["ratio"]):  # the flat z axis gets few labels, not plotly's default
        assert 2 <= n <= max(2, round(7 * ratio)), view
    assert view["nticks"][2] < view["nticks"][0]
    assert page.errors == []
    page.close()
