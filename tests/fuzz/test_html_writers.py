"""Every HTML and Markdown writer, fed random user strings (names, labels, axis keys, paths,
``--set`` options), writes an inert page: only the writers' own tags and no event handler
(``inert.assert_inert``), every link and image one of the report's own files, the string shown
as the text it is, and no plotly string carrying markup of the string's (plotly draws ``<a>`` and
``<span style>`` in its labels). The Markdown files, rendered by markdown-it as GitHub would
(raw HTML on, tables), hold no link, image or tag of the string's either, and no bare URL,
``www.`` name or e-mail address that GitHub would link.
"""

from __future__ import annotations

import re
import unicodedata

import numpy as np
import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from inert import HOSTILE, assert_inert, structure
from swarmfield.scenario.load import load_scenario
from swarmfield.studies import compare as compare_mod
from swarmfield.studies import degrade as degrade_mod
from swarmfield.studies.maps import StudyMap, map_page
from swarmfield.studies.rows import Row
from swarmfield.view import html as html_mod
from swarmfield.view.escape import local_target, md_code, md_text, plot_text
from swarmfield.view.study_figures import compare_figure, degrade_figure, map_figure

MarkdownIt = pytest.importorskip("markdown_it", reason="markdown-it-py is not installed").MarkdownIt

#: What a hostile file holds most: the characters that open HTML, Markdown and URLs, and words
#: that make schemes and handlers; with any Unicode text beside them.
_PIECES = list("<>&\"'`*_[]()!|\\#:/=;@$~-+.{}% \n\r\t\u2028\x00") + [
    "javascript:",
    "data:",
    "http://127.0.0.1:9/",
    "//x.org",
    "www.",
    "<script>",
    "</script>",
    "<img src=x onerror=alert(1)>",
    " onmouseover=",
    "1. ",
    "- ",
    "---",
    "    ",
    "&lt;",
    "&#60;",
    "a@b.co",
]
USER = st.one_of(
    st.lists(st.sampled_from(_PIECES) | st.text(max_size=4), max_size=12).map("".join),
    st.text(max_size=40),
    st.sampled_from(HOSTILE),
)

#: GitHub-like Markdown: CommonMark with raw HTML and tables (its bare links: ``_BARE``).
MD = MarkdownIt("commonmark", {"html": True}).enable("table")
#: What GitHub links bare in text: a URL's ``://``, an e-mail's ``@``, a ``www.`` name; escaped, none links.
_BARE = re.compile(r"(?<!\\)(:/|@)|(?i:www)\.")


@pytest.fixture(scope="module", autouse=True)
def _no_plotly_library():
    """plotly's 4 MB library, which no name touches, left out of the pages: each example parses
    only what the writers made of the names."""
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(html_mod._Figures, "__init__", lambda self: setattr(self, "first", False))
        yield


#: The control characters html_text writes as spaces (all but tab, line feed, carriage return).
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")


def _shown(text: str) -> str:
    """``text`` as a page shows it: control characters and line separators as spaces, runs of
    white space as one."""
    text = "".join(" " if unicodedata.category(c)[0] == "C" or c in "\u2028\u2029" else c for c in str(text))
    return " ".join(text.split())


def _text_of(page: str) -> str:
    return _shown("".join(structure(page).text))


#: The markup the figures themselves put in plotly strings; anything else with ``<`` came from a name.
_OUR_PLOTLY_TAGS = re.compile(r"<br>|<extra></extra>")


def _plotly_strings(fig) -> list[str]:
    out = []

    def walk(v):
        if isinstance(v, str):
            out.append(v)
        elif isinstance(v, dict):
            for k, x in v.items():
                if k not in ("hovertemplate", "texttemplate"):  # the figures' own templates
                    walk(x)
        elif isinstance(v, (list, tuple)):
            for x in v:
                walk(x)

    walk(fig.to_plotly_json())
    return out


def assert_plotly_inert(fig) -> None:
    """No plotly string of ``fig`` holds markup other than the figures' own line breaks."""
    for s in _plotly_strings(fig):
        assert "<" not in _OUR_PLOTLY_TAGS.sub("", s), s


def assert_markdown_inert(md: str) -> None:
    """``md`` rendered as GitHub would: every tag one Markdown makes, every link and image local."""
    page = MD.render(md)
    p = structure(page)
    tags = {t for t, _ in p.tags}
    assert tags <= {"h1", "h2", "p", "table", "thead", "tbody", "tr", "th", "td", "code", "img", "a", "ul", "li"}, tags
    assert all(local_target(link) for link in p.links), p.links
    assert not [a for _, attrs in p.tags for a in attrs if a.startswith("on")]


# the writers' rows: every column a writer reads, the identity columns replaced by user strings
_ROW = dict(
    scenario="case1_r5", law="thesis", safety="none", agents=5, factor="none", level=0.0, min_distance=0.9,
    violating_pairs=0, convergence_time=2.2, liveness=1.0, jam_time=0.0, failsafe_samples=0,
    control_effort_mean=1.5, wall_s=0.3, overrides="--set duration=1", first_violation_time=None,
    min_obstacle_distance=None, obstacle_violation=False, infeasible_samples=0, infeasible_agents=0,
    saturated_time_mean=0.0,
)  # fmt: skip


def _rows(law: str, overrides: str) -> list[Row]:
    rows = []
    for factor, level in (("none", 0.0), ("position_noise", 0.1), ("latency", 2.0)):
        for lw in (law, "thesis"):
            rows.append(Row(**{**_ROW, "law": lw, "factor": factor, "level": level, "overrides": overrides}))
    return rows


@given(name=USER, description=USER, key=USER)
@example(name=" ".join(HOSTILE), description="\r\n".join(HOSTILE), key="<b onclick=x>k</b>")
def test_run_report_shows_the_scenarios_name_as_text(name, description, key):
    scn = load_scenario("case1", ["duration=0.2"]).model_copy(update={"name": name, "description": description})
    page = html_mod.run_report(None, {"min_distance": 0.9, key: "<i>", "list": [1, 2]}, scn)
    assert_inert(page)
    p = structure(page)
    # whole, each a text node of its own (a control character such as NUL as a space: html_text)
    assert all(_CONTROL.sub(" ", s) in p.text for s in (name, key) if s)
    assert _shown(description) in _text_of(page)


@given(scenario=USER, law=USER, overrides=USER)
@example(scenario="[j](javascript:alert(1)) ![i](http://127.0.0.1:9/i.png)", law="<script>x</script>", overrides="")
def test_degrade_report_and_markdown_are_inert(scenario, law, overrides):
    rows = _rows(law, overrides)
    md = degrade_mod._markdown(scenario, rows, 0.01)
    assert_markdown_inert(md)
    page = degrade_mod.report_page(scenario, md, rows, ["position_noise", "latency"])
    assert_inert(page)
    text = _text_of(page)
    assert _shown(scenario) in text and _shown(law) in text
    for metric in ("min_distance", "convergence_time"):
        assert_plotly_inert(degrade_figure(rows, [law, "latency"], {law: scenario}, metric))


@given(law=USER, safety=USER, overrides=USER)
def test_compare_report_and_markdown_are_inert(law, safety, overrides):
    rows = [Row(**{**r.to_dict(), "safety": safety}) for r in _rows(law, overrides) if r.factor == "none"]
    md = compare_mod._markdown(rows, [])
    assert_markdown_inert(md)
    fig = compare_figure(rows)
    assert_plotly_inert(fig)
    page = html_mod.study_report("swarmfield compare", md, {"runs": fig})
    assert_inert(page)
    assert _shown(law) in _text_of(page) and _shown(safety) in _text_of(page)


@given(name=USER, x=USER, y=st.none() | USER, z=USER)
@example(name="</script><script>alert(1)</script>", x="<a href='javascript:x'>x</a>", y=None, z="z")
def test_plot_page_shows_the_studys_name_and_axes_as_text(name, x, y, z):
    xs = np.array([6.0, 7.0])
    if y is None:
        v = np.array([0.8, np.nan])
        m = StudyMap(x, None, z, xs, None, v, v, v, np.array([2, 0]), 0, 1.0, {None: 7.0})
    else:
        v = np.array([[0.8, 1.2], [np.nan, 0.9]])
        m = StudyMap(x, y, z, xs, np.array([1.0, 2.0]), v, v, v, np.ones((2, 2)), 0, 1.0, {1.0: 7.0, 2.0: None})
    assert_plotly_inert(map_figure(m, name))
    page = map_page(m, name)
    assert_inert(page)
    assert _shown(name) in _text_of(page) and _shown(z) in _text_of(page)


@given(text=USER)
@example(text="1. not a list")
@example(text="--- not a rule")
@example(text="    not code")
@example(text="a@b.co www.x.org http://x.org")
def test_markdown_text_renders_as_exactly_its_characters(text):
    """One ``md_text`` and one ``md_code`` in a heading, a paragraph's start, a table cell and a
    list item: each rendered (by markdown-it and by the reports' own converter) is the text itself."""
    t, c = md_text(text), md_code(text)
    assert not _BARE.search(t.replace("\\\\", "")), t  # an escaped backslash escapes nothing after it
    md = f"# {t}\n\n{t}\n\n| a | b |\n|---|---|\n| {t} | {c} |\n\n- {t}\n"
    assert_markdown_inert(md)
    want = _shown(text)
    for page in (MD.render(md), html_mod.markdown_to_html(md)):
        p = structure(page)
        assert not [t for t, _ in p.tags if t in ("a", "img", "em", "ol", "hr", "pre", "script")], page
        found = re.findall(r"<(h1|p|li|td)>(.*?)</\1>", page, re.S)
        blocks = [_shown("".join(structure(body).text)) for _, body in found]
        assert blocks.count(want) >= 5 if want else True, (want, blocks)  # heading, paragraph, 2 cells, item
    assert_inert(html_mod.markdown_to_html(md))


@given(text=USER)
def test_plotly_text_carries_no_markup(text):
    """``plot_text``: every ``<`` becomes an entity (plotly draws ``&lt;`` as ``<``), so no tag of
    the text's is drawn, whatever else it holds."""
    assert "<" not in plot_text(text) and ">" not in plot_text(text)
    assert plot_text(text).replace("&lt;", "<").replace("&gt;", ">").replace("&amp;", "&") == str(text)


@given(target=USER)
@example(target="javascript:alert(1)")
@example(target="../x.png")
@example(target="/etc/passwd")
@example(target="//127.0.0.1/x.png")
def test_a_link_in_a_report_is_one_of_its_own_files_or_text(target):
    """``markdown_to_html``: a link or an image to anything but the report's own files is text."""
    page = html_mod.markdown_to_html(f"[a]({target}) ![b]({target}) [c](figures/c.png)")
    assert_inert(page)
    links = structure(page).links
    assert "figures/c.png" in links and all(local_target(u) and ".." not in u.split("/") for u in links)
