"""Opening swarmfield's HTML reports in a real headless Chromium (Playwright) for the tests.

A browser is found at ``SWARMFIELD_CHROMIUM``, else Debian's ``/usr/bin/chromium``, else the one
``playwright install chromium`` downloads; where none is, the tests that need one are skipped with
the reason. ``.ci/run`` installs Debian's chromium where it runs as root with apt.
"""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path

import pytest

ARGS = [
    "--headless=new",
    "--no-sandbox",  # tests run as root in containers
    "--disable-gpu",
    "--disable-background-networking",  # a closed network: no update or sync connections
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
]


def chromium_path() -> str | None:
    """The Chromium binary to drive, or None (then Playwright's own, if it installed one)."""
    for candidate in (os.environ.get("SWARMFIELD_CHROMIUM"), "/usr/bin/chromium", shutil.which("chromium")):
        if candidate and Path(candidate).is_file():
            return candidate
    return None


def launch(pw):
    """A headless Chromium from Playwright ``pw`` (:func:`chromium_path`'s, else Playwright's own),
    or a skip that says why there is none and how to install one."""
    path = chromium_path()
    try:
        return pw.chromium.launch(executable_path=path, args=ARGS) if path else pw.chromium.launch(args=ARGS)
    except Exception as exc:  # noqa: BLE001 - no browser on this machine
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        pytest.skip(
            f"no Chromium to run the HTML reports in (apt install chromium, or playwright install chromium): {first}"
        )


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium for the module, or a skip that says why there is none."""
    sync = pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install '.[test]')")
    pw = sync.sync_playwright().start()
    try:
        b = launch(pw)
        yield b
        b.close()
    finally:
        pw.stop()


#: The only URL schemes a report may load from: its own files and inline data.
LOCAL_SCHEMES = ("file:", "data:", "about:", "blob:")


class Page:
    """A report opened from disk, with the console errors and page errors it raised, every request
    it made (one that is not a file or inline data is blocked, and kept in ``requests``) and every
    dialog a script opened (dismissed, kept in ``dialogs``)."""

    def __init__(self, browser, path: Path):
        self.errors: list[str] = []
        self.requests: list[str] = []
        self.dialogs: list[str] = []
        self.page = browser.new_page(viewport={"width": 1400, "height": 1000})
        self.page.set_default_timeout(120_000)  # plotly's 4 MB of JavaScript on 2 busy cores
        self.page.on("console", lambda m: self.errors.append(m.text) if m.type == "error" else None)
        self.page.on("pageerror", lambda e: self.errors.append(str(e)))
        self.page.on("request", lambda r: self.requests.append(r.url))
        self.page.on("dialog", lambda d: (self.dialogs.append(d.message), d.dismiss()))
        self.page.route(
            "**/*", lambda route: route.continue_() if route.request.url.startswith(LOCAL_SCHEMES) else route.abort()
        )
        self.page.goto(Path(path).resolve().as_uri())
        self.page.wait_for_function("() => window.Plotly !== undefined || !document.querySelector('.plotly-graph-div')")
        self.page.wait_for_timeout(300)

    def traces(self) -> dict[str, int]:
        """Figure div id -> number of traces plotly drew."""
        return self.page.evaluate(
            "() => Object.fromEntries(Array.from(document.querySelectorAll('.plotly-graph-div'))"
            ".map(d => [d.id, d.data.length]))"
        )

    def evaluate(self, script: str, arg=None):
        return self.page.evaluate(script, arg)

    def close(self):
        self.page.close()


def drag_slider(page: Page, div_id: str, fraction: float) -> dict:
    """Click the figure's slider rail at ``fraction`` of its length, as a user would; return the
    slider's active step and the animated trace's first x before and after."""
    p = page.page
    before = page.evaluate(f"() => document.getElementById('{div_id}')._fullData[1].x[0]")
    rail = p.locator(f"#{div_id} .slider-rail-rect").first
    rail.scroll_into_view_if_needed()
    box = rail.bounding_box()
    p.mouse.click(box["x"] + fraction * box["width"], box["y"] + box["height"] / 2)
    p.wait_for_timeout(500)
    after = page.evaluate(f"() => document.getElementById('{div_id}')._fullData[1].x[0]")
    active = page.evaluate(f"() => document.getElementById('{div_id}')._fullLayout.sliders[0].active")
    return {"before": before, "after": after, "active": active}


def metrics_table(page: Page) -> dict:
    """The metrics table as key -> value, each parsed from its cell's exact value (``data-value``,
    the JSON of metrics.json)."""
    rows = page.evaluate(
        "() => Array.from(document.querySelectorAll('#metrics tr')).slice(1)"
        ".map(r => [r.querySelector('th').textContent, r.querySelector('td').dataset.value])"
    )
    return {k: json.loads(v) for k, v in rows}


def metrics_shown(page: Page) -> dict:
    """The metrics table as key -> the text a reader sees in the cell."""
    rows = page.evaluate(
        "() => Array.from(document.querySelectorAll('#metrics tr')).slice(1)"
        ".map(r => [r.querySelector('th').textContent, r.querySelector('td').textContent])"
    )
    return dict(rows)


def check_metrics_readable(page: Page, metrics: dict, digits: int = 4) -> None:
    """Each number a reader sees in the metrics table is the exact value to ``digits`` significant
    digits (``2.155``, never ``2.1550000000000002``); none, yes/no and lists likewise."""
    import re

    for key, text in metrics_shown(page).items():
        value = metrics[key]
        for shown, exact in zip(re.findall(r"-?[0-9][0-9.e+-]*", text), value if isinstance(value, list) else [value]):
            if isinstance(exact, float):
                mantissa = shown.lstrip("-").split("e")[0].replace(".", "").lstrip("0")
                assert len(mantissa) <= digits, f"{key}: {text!r} has more than {digits} significant digits"
                assert abs(float(shown) - exact) <= 5e-4 * abs(exact) + 1e-300, f"{key}: {text!r} is not {exact}"
        if value is None:
            assert text == "none", f"{key}: {text!r}"


def run_view(page: Page, div_id: str) -> dict:
    """The trajectory view of a run figure: 2-D (its axes' ranges, one metre as long on both) or
    3-D (each scene axis's tick count and the scene's aspect ratio)."""
    return page.evaluate(
        f"""() => {{
        const l = document.getElementById('{div_id}')._fullLayout;
        if (!l.scene) return {{dims: 2, x: l.xaxis.range, y: l.yaxis.range, anchor: l.yaxis.scaleanchor}};
        return {{dims: 3, nticks: ['x', 'y', 'z'].map(a => l.scene[a + 'axis'].nticks),
                 ratio: ['x', 'y', 'z'].map(a => l.scene.aspectratio[a])}};
    }}"""
    )


def run_traces(n_agents: int, thesis: bool, obstacles: bool) -> int:
    """paths, agents, two time curves, V_i of up to 12 agents, a cursor per time plot, obstacles."""
    return 2 + 2 + (min(n_agents, 12) if thesis else 0) + (3 if thesis else 2) + (1 if obstacles else 0)


def check_reproduction_report(browser, folder) -> None:
    """The reproduction's report.html (called by the test that runs reproduce --quick)."""
    page = Page(browser, folder / "report.html")
    traces = page.traces()
    assert traces["table_2_1_rmin"] == 3  # one curve per potential
    assert traces["case1_sinusoidal"] == run_traces(5, thesis=True, obstacles=False)
    assert traces["obstacles_sinusoidal"] == run_traces(2, thesis=True, obstacles=True)
    assert traces["n_study"] == 7  # t_c and r_min per potential, and the start-spacing radius
    check_legend_colours(page, "n_study")
    assert run_view(page, "case1_sinusoidal")["dims"] == 2  # a planar swarm: drawn in its plane
    moved = drag_slider(page, "case1_sinusoidal", 0.5)
    assert moved["active"] > 0 and moved["after"] != moved["before"]
    text = page.evaluate("() => document.body.innerText")
    for value in ("1.7896", "2.5216", "2.5781", "Table 2.1"):
        assert value in text
    assert page.evaluate("() => document.querySelectorAll('table').length") >= 5
    assert page.errors == []
    page.close()


def check_legend_colours(page: Page, div_id: str) -> None:
    """Every colour a trace of the figure is drawn in is the colour of a trace in its legend, and the
    potential families have the colours of the PNG figures (FAMILY_COLOURS)."""
    from swarmfield.view.plots import FAMILY_COLOURS

    traces = page.evaluate(
        f"() => document.getElementById('{div_id}')._fullData.map(d => "
        "({name: d.name, legend: d.showlegend, line: d.line && d.line.color, marker: d.marker && d.marker.color}))"
    )
    in_legend = {t["line"] for t in traces if t["legend"]} | {t["marker"] for t in traces if t["legend"]}
    for t in traces:
        assert t["line"] in in_legend, f"{t['name']}: drawn in {t['line']}, a colour in no legend entry"
        if t["name"] in FAMILY_COLOURS:
            assert t["line"] == FAMILY_COLOURS[t["name"]], f"{t['name']}: {t['line']}, not its PNG colour"


def check_compare_report(browser, folder, traces: int) -> None:
    """A comparison's report.html (called by the test that runs compare): ``traces`` = laws x filters."""
    import csv

    page = Page(browser, folder / "report.html")
    assert page.traces() == {"runs": traces}
    hover = page.evaluate("() => document.getElementById('runs')._fullData[0].text[0]")
    assert "scenario: " in hover and "--set" in hover
    cells = page.evaluate("() => Array.from(document.querySelectorAll('td')).map(td => td.textContent)")
    for row in csv.DictReader((folder / "comparison.csv").open()):  # each run's least distance, as printed
        assert any(f"{float(row['min_distance']):.3f}" in c for c in cells)
    assert page.errors == []
    page.close()


def check_degrade_report(browser, folder, laws: int, factors: int) -> None:
    """A degrade report.html (called by the test that runs degrade): each figure draws every row."""
    import csv
    import math

    page = Page(browser, folder / "report.html")
    assert page.traces() == {"min_distance": laws * factors, "convergence_time": laws * factors}
    rows = list(csv.DictReader((folder / "degrade.csv").open()))
    ys = page.evaluate("() => document.getElementById('min_distance')._fullData.map(d => Array.from(d.y))")
    drawn = sorted(round(y, 9) for trace in ys for y in trace)
    expected = [round(float(r["min_distance"]), 9) for r in rows if r["factor"] == "none"] * factors
    expected += [round(float(r["min_distance"]), 9) for r in rows if r["factor"] != "none"]
    assert drawn == sorted(expected) and not any(math.isnan(y) for y in drawn)
    hover = page.evaluate("() => document.getElementById('min_distance')._fullData[0].text[1]")
    assert "factor: " in hover and "--set" in hover
    assert page.errors == []
    page.close()
