"""MkDocs hooks: links from a docs page to the repository's source files, and docstrings' roles.

The pages link to source as ``[backup.py](../src/swarmfield/safety/backup.py)``, which works when
they are read on the repository's web view but points outside the site that ``mkdocs build``
makes. This hook rewrites each such link: a module documented in the API reference becomes a
cross-reference to it (resolved, or failed, by mkdocstrings' autorefs); any other file of the
repository becomes its path in code. A link to a file that does not exist is a warning, which
``mkdocs build --strict`` turns into an error.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

log = logging.getLogger("mkdocs.hooks.source_links")

ROOT = Path(__file__).resolve().parents[1]
_LINK = re.compile(r"\[([^\]]+)\]\((\.\./[^)#\s]+)\)")
_DOCUMENTED: set[str] = set()


def on_config(config):
    # the modules the API pages document: every "::: swarmfield.x" directive under docs/api
    _DOCUMENTED.clear()
    for page in (Path(config["docs_dir"]) / "api").glob("*.md"):
        _DOCUMENTED.update(re.findall(r"^::: (swarmfield[\w.]*)", page.read_text(), flags=re.M))
    return config


def on_page_markdown(markdown, page, config, files):
    here = (Path(config["docs_dir"]) / page.file.src_path).parent

    def rewrite(match: re.Match) -> str:
        text, target = match.group(1), match.group(2)
        path = (here / target).resolve()
        if not path.is_relative_to(ROOT) or not path.exists():
            log.warning("%s links to %s, which is not a file of the repository", page.file.src_path, target)
            return match.group(0)
        rel = path.relative_to(ROOT).as_posix()
        if rel.startswith("src/") and rel.endswith(".py"):
            module = rel[len("src/") : -len(".py")].replace("/", ".").removesuffix(".__init__")
            if module in _DOCUMENTED:
                return f"[{text}][{module}]"
        return f"{text} (`{rel}`)"

    return _LINK.sub(rewrite, markdown)


# The docstrings cross-reference in reStructuredText roles (:func:`name`, :class:`~mod.Name`), which
# mkdocstrings renders as the role's text before the code: keep the code, drop the role and the "~".
_ROLE = re.compile(r":(?:py:)?(?:mod|func|class|meth|data|attr|exc|obj|const):<code>~?")


def on_page_content(html, page, config, files):
    return _ROLE.sub("<code>", html)
