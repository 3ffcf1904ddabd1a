"""Each kind of HTML report in a real headless Chromium: no console errors, the expected traces,
the slider moves the frame, and the tables show the numbers the files hold."""

from __future__ import annotations

import json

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
