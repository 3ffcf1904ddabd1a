"""The README's links into the repository resolve: each file exists, and each #anchor is a heading of it.

(The pages of docs/ are checked by ``mkdocs build --strict``, which does not read the README.)
"""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _slug(heading: str) -> str:
    # the anchors GitHub and MkDocs' toc give a heading: lower case, punctuation dropped, spaces to dashes
    text = re.sub(r"[^\w\- ]", "", heading.strip().lower().replace("`", ""))
    return text.replace(" ", "-")


def _anchors(page: Path) -> set[str]:
    return {_slug(m) for m in re.findall(r"^#+ (.+)$", page.read_text(), flags=re.M)}


def test_readme_links_resolve():
    links = re.findall(r"\]\(([^)\s]+)\)", (ROOT / "README.md").read_text())
    local = [link for link in links if not re.match(r"[a-z]+://", link)]
    assert local, "the README links into docs/"
    for link in local:
        path, _, anchor = link.partition("#")
        target = ROOT / path
        assert target.exists(), f"README links to {path}, which does not exist"
        if anchor:
            assert anchor in _anchors(target), f"README links to {link}: no such heading in {path}"


def test_slug_matches_the_headings_in_use():
    assert _slug("The main job and the test suite") == "the-main-job-and-the-test-suite"
    assert _slug("Sensing and communication (`sensing`)") == "sensing-and-communication-sensing"
