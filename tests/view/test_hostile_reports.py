"""Reports are inert: a scenario's or a study's hostile name is shown as text in ``run``'s,
``degrade``'s and ``plot``'s HTML, never run as a script, followed as a link or fetched.

Each page is parsed: the whole name is in its text (none of its tags was read as one), and it
has no link, image or script of the name's. Then each is opened in headless Chromium: no script
from a name runs (``window.__pwned`` stays unset, no dialog opens), every request the page makes is
to its own files or inline data, every link and image points into the report's folder, and the
console stays clean.
"""

from __future__ import annotations

import html
import os
from pathlib import Path

import pytest
import yaml

from browser import LOCAL_SCHEMES, Page
from inert import HOSTILE, assert_inert
from swarmfield.cli import main
from swarmfield.scenario.load import load_scenario, scenario_data

NAME = " ".join(HOSTILE)
#: A scenario path whose folders spell a javascript: link, a remote image and an event handler.
HOSTILE_DIR = "[j](javascript:window.__pwned=3) ![i](http://127.0.0.1:9/i.png) <img src=x onerror=window.__pwned=2>"


def _scenario_file(path: Path, name: str) -> Path:
    data = scenario_data(load_scenario("case1", ["duration=0.2"]))
    data.update(name=name, description=name)
    os.makedirs(os.path.dirname(str(path)), exist_ok=True)
    Path(path).write_text(yaml.safe_dump(data))
    return path


def _shown(name: str) -> str:
    """``name`` as a report shows it in one line (Markdown's text has no line breaks)."""
    return " ".join(name.split())


@pytest.fixture(scope="module")
def reports(tmp_path_factory):
    """kind -> (report.html written with hostile names, the names it must show as text)."""
    from swarmfield.studies.degrade import degrade
    from swarmfield.studies.maps import write_map
    from swarmfield.studies.sweep import sweep

    base = tmp_path_factory.mktemp("hostile")
    scn = _scenario_file(base / "s.yaml", NAME)
    assert main(["run", str(scn), "--out", str(base / "run"), "--quiet"]) == 0
    # degrade names its scenario by the path given: folders of hostile names, and a hostile --set
    path = f"{base}/{HOSTILE_DIR}/s.yaml"
    _scenario_file(path, NAME)
    override = "description=<img src=http://127.0.0.1:9/o.png onerror=window.__pwned=7>"
    degrade(path, levels={"position_noise": (0.1,)}, base_overrides=[override], out=base / "dg")
    study = base / "study.yaml"
    axes = {"swarm.formation.ring.radius": {"values": [6.0, 7.0]}}
    study.write_text(yaml.safe_dump({"name": NAME, "scenario": "case1", "set": {"duration": 0.2}, "axes": axes}))
    sweep(study, base / "sw", workers=0)
    figure, _ = write_map(base / "sw", "swarm.formation.ring.radius", "min_distance")
    return {
        "run": (base / "run" / "report.html", [NAME]),
        "degrade": (base / "dg" / "report.html", [path]),
        "plot": (figure.with_suffix(".html"), [_shown(NAME)]),
    }


@pytest.mark.parametrize("kind", ["run", "degrade", "plot"])
def test_a_hostile_name_is_shown_as_text_and_adds_no_link_or_script(reports, kind):
    path, names = reports[kind]
    page = path.read_text(encoding="utf-8")
    parsed = assert_inert(page, names)
    text = "".join(parsed.text)
    for name in names:  # the whole name is text: none of its tags was read as a tag (YAML reads \r as \n)
        assert name.replace("\r", "\n") in text, name


def test_degrade_markdown_shows_the_path_as_text(reports):
    from markdown_it import MarkdownIt

    path, names = reports["degrade"]
    md = (path.parent / "degrade.md").read_text()
    rendered = MarkdownIt("commonmark", {"html": True}).enable("table").render(md)
    assert "<a " not in rendered and "<img" not in rendered and "<script" not in rendered
    assert html.escape(names[0], quote=False) in rendered.replace("&quot;", '"')


@pytest.mark.heavy
@pytest.mark.parametrize("kind", ["run", "degrade", "plot"])
def test_a_hostile_report_runs_nothing_and_fetches_nothing_in_chromium(browser, reports, kind):
    path, names = reports[kind]
    page = Page(browser, path)
    page.page.mouse.move(300, 40)  # over the heading: an injected onmouseover would fire
    assert page.evaluate("() => window.__pwned") is None
    assert page.dialogs == []
    assert [u for u in page.requests if not u.startswith(LOCAL_SCHEMES)] == []
    folder = path.parent.resolve().as_uri()
    hrefs = page.evaluate("() => Array.from(document.querySelectorAll('[href]')).map(e => e.href)")
    srcs = page.evaluate("() => Array.from(document.querySelectorAll('[src]')).map(e => e.src)")
    assert all(u.startswith(folder + "/") for u in hrefs + srcs), hrefs + srcs
    text = page.evaluate("() => document.body.innerText")
    assert _shown(names[0]) in _shown(text)  # the name, shown as the text it is
    assert page.errors == []
    page.close()


def test_without_a_chromium_the_browser_tests_skip_saying_why(tmp_path):
    """No Debian chromium and no Playwright browser (an empty browsers folder): a skip naming the
    missing browser and both ways to install one, not an error. In a process of its own: one
    process runs one Playwright at a time, and this module's browser may be open."""
    import subprocess
    import sys

    pytest.importorskip("playwright.sync_api", reason="playwright is not installed (pip install '.[test]')")
    script = (
        "import pytest, browser\n"
        "from playwright.sync_api import sync_playwright\n"
        "browser.chromium_path = lambda: None\n"
        "with sync_playwright() as pw:\n"
        "    try:\n"
        "        browser.launch(pw)\n"
        "        print('launched')\n"
        "    except pytest.skip.Exception as exc:\n"
        "        print('skip:', exc.msg)\n"
    )
    env = {**os.environ, "PLAYWRIGHT_BROWSERS_PATH": str(tmp_path)}
    tests = str(Path(__file__).parents[1])
    env["PYTHONPATH"] = os.pathsep.join([tests, env.get("PYTHONPATH", "")])
    out = subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    said = out.stdout.strip().splitlines()
    assert len(said) == 1 and said[0].startswith("skip: no Chromium"), said
    assert "apt install chromium" in said[0] and "playwright install chromium" in said[0]


def test_a_control_character_in_a_name_or_description_is_not_written_into_the_page():
    """A NUL (or another C0/C1 control) from the scenario is a parse error in HTML: written as a space."""
    from swarmfield.view.html import run_report

    scn = load_scenario("case1", ["duration=0.2"]).model_copy(
        update={"name": "n\x00m", "description": "a\x00b\x07c\x9f"}
    )
    page = run_report(None, {"complete": True}, scn)
    assert not any(ch in page for ch in "\x00\x07\x9f")
    assert "a b c " in page and "n m" in page
