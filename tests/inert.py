"""Checks that a report swarmfield wrote is inert: a name from a user's file is shown, never acted on.

:func:`structure` parses an HTML page (Python's own parser, no browser) into its tags and
attribute names, outside script bodies; a page written with a hostile name must have the same
structure as the page written with a plain one, every ``href`` and ``src`` must be one of the
report's own files, and no script may carry the name's raw ``<``. ``tests/browser.py`` opens the
same pages in Chromium.
"""

from __future__ import annotations

import re
from html.parser import HTMLParser

#: Names as a hostile file would give them: scripts, event handlers, ``javascript:`` links,
#: remote images (in HTML and in Markdown), quotes that close attributes, a closing script tag,
#: Markdown table breaks and line breaks, and mathtext for the PNG figures beside the pages.
HOSTILE = [
    "<script>window.__pwned = 1; alert(1)</script>",
    '"><img src=http://127.0.0.1:9/x.png onerror="window.__pwned = 2">',
    "[click](javascript:window.__pwned=3) ![remote](http://127.0.0.1:9/i.png)",
    "<a href='javascript:window.__pwned=4'>a</a> <iframe src=https://127.0.0.1:9/></iframe>",
    "</script><script>window.__pwned = 5</script>",
    "x' onmouseover='window.__pwned=6' y=\"z\" | cell | break\nnext line\r`code` **strong** www.example.com",
    '<span style="fill: url(http://127.0.0.1:9/s.svg#a)">styled</span> &lt;script&gt; &#60;b&#62;',
    "$\\foo{$ 5$$ (mathtext that matplotlib cannot parse, for the PNG figures beside the pages)",
]

#: Tags a report may hold (what the writers emit); any other tag came from a name.
TAGS = {
    "html", "head", "meta", "title", "style", "body", "h1", "h2", "h3", "h4", "h5", "h6", "p", "ul", "li",
    "table", "tr", "th", "td", "pre", "code", "strong", "a", "img", "hr", "div", "script",
}  # fmt: skip


class _Parse(HTMLParser):
    def __init__(self):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, tuple[str, ...]]] = []
        self.links: list[str] = []
        self.scripts: list[str] = []
        self.text: list[str] = []
        self._in_script = False

    def handle_starttag(self, tag, attrs):
        self.tags.append((tag, tuple(sorted(k for k, _ in attrs))))
        self.links += [v or "" for k, v in attrs if k in ("href", "src", "action", "formaction", "data")]
        self._in_script = tag == "script"
        if self._in_script:
            self.scripts.append("")

    def handle_endtag(self, tag):
        if tag == "script":
            self._in_script = False

    def handle_data(self, data):
        if self._in_script:
            self.scripts[-1] += data
        else:
            self.text.append(data)


def structure(page: str) -> _Parse:
    """The page's tags (name, attribute names), link targets, script bodies and text."""
    p = _Parse()
    p.feed(page)
    p.close()
    return p


_LOCAL = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*(/[A-Za-z0-9_][A-Za-z0-9_.-]*)*(#[A-Za-z0-9_-]+)?")


def assert_inert(page: str, names: list[str] = ()) -> _Parse:
    """Assert what holds for every report whatever the names in it: only the writers' tags, no
    event-handler attribute, every link and image one of the report's own files (a relative path
    of plain names), no script loaded from elsewhere, and no raw ``<`` of ``names`` in a script."""
    p = structure(page)
    tags = {t for t, _ in p.tags}
    assert tags <= TAGS, sorted(tags - TAGS)
    handlers = [(t, a) for t, attrs in p.tags for a in attrs if a.startswith("on")]
    assert not handlers, handlers
    assert all(_LOCAL.fullmatch(link) for link in p.links), p.links
    assert not [attrs for t, attrs in p.tags if t == "script" and "src" in attrs]
    for name in names:
        for line in str(name).splitlines():
            if "<" in line:
                assert not any(line in body for body in p.scripts), line
    return p


def same_structure(page: str, plain: str) -> None:
    """Assert that ``page`` (written with hostile names) has the tags and attributes of ``plain``
    (the same report written with plain names): no name added or closed an element."""
    a, b = structure(page).tags, structure(plain).tags
    assert a == b, [x for x in a if x not in b][:5] or [x for x in b if x not in a][:5]
