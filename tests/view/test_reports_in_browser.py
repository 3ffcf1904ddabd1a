"""Each kind of HTML report in a real headless Chromium: no console errors, the expected traces,
the slider moves the frame, and the tables show the numbers the files hold."""

from __future__ import annotations

import csv
import json
import math

import pytest

from browser import Page, drag_slider, metrics_table, run_traces
from swarmfield.cli import main


@pytest.mark.heavy
def test_run_report(browser, tmp_path):
    out = tmp_path / "c1"
    assert main(["run", "obstacles", "--set", "duration=1", "--out", str(out), "--quiet"]) == 0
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
    assert page.errors == []
    page.close()


@pytest.mark.heavy
def test_compare_and_degrade_reports(browser, tmp_path):
    comp = tmp_path / "cmp"
    argv = ["compare", "--laws", "thesis:gradient,olfati_saber", "--scenarios", "case1_r8", "--out", str(comp)]
    assert main([*argv, "--quiet"]) == 0
    page = Page(browser, comp / "report.html")
    assert page.traces() == {"runs": 4}  # two laws x (none, cbf)
    hover = page.evaluate("() => document.getElementById('runs').data[0].text[0]")
    assert "scenario: case1_r8" in hover and "--set" in hover
    rows = list(csv.DictReader((comp / "comparison.csv").open()))
    cells = page.evaluate("() => Array.from(document.querySelectorAll('td')).map(td => td.textContent)")
    for row in rows:  # every run's least distance, as the Markdown prints it, is in the page's tables
        assert any(f"{float(row['min_distance']):.3f}" in c for c in cells)
    assert page.errors == []
    page.close()

    deg = tmp_path / "deg"
    argv = ["degrade", "case1", "--position-noise", "0.1", "--velocity-noise", "none", "--latency", "2"]
    assert main([*argv, "--loss", "none", "--set", "duration=1", "--out", str(deg), "--quiet"]) == 0
    page = Page(browser, deg / "report.html")
    assert page.traces() == {"min_distance": 2, "convergence_time": 2}  # one law, two factors
    rows = list(csv.DictReader((deg / "degrade.csv").open()))
    ys = page.evaluate("() => document.getElementById('min_distance').data.map(d => Array.from(d.y))")
    drawn = sorted(round(y, 9) for trace in ys for y in trace)
    expected = sorted(round(float(r["min_distance"]), 9) for r in rows if r["factor"] == "none") * 2
    expected += [round(float(r["min_distance"]), 9) for r in rows if r["factor"] != "none"]
    assert drawn == sorted(expected)
    assert not any(math.isnan(y) for y in drawn)
    assert page.errors == []
    page.close()
