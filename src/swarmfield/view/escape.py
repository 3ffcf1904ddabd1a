"""Text from a user's files into the reports: escaped once, here, for every writer.

A scenario's or a study's name, an axis key, a file path or a ``--set`` option can hold any
characters. Every HTML page, plotly figure and Markdown file swarmfield writes puts such text
through one of these functions, so that a report shows the text and never acts on it: no tag,
no link, no image and no script comes from a name. Links and images in the reports point only
at the report's own files (:func:`local_target`), so a report opened offline fetches nothing.
"""

from __future__ import annotations

import html
import re
import unicodedata

import numpy as np

__all__ = ["html_text", "plot_text", "md_text", "md_code", "local_target", "csv_cell", "csv_table"]

#: Characters backslash-escaped in Markdown text: every ASCII punctuation mark that opens a
#: construct (emphasis, code, links, images, raw HTML, tables, headings, autolinks: the ``:`` of
#: a URL's ``://`` and the ``@`` of an e-mail address, which GitHub links bare; ``$`` of its
#: math). A ``:`` before anything else (``thesis:sinusoidal``) opens nothing and is kept; a ``_``
#: between two letters or digits opens no emphasis (CommonMark's flanking rules) and is kept:
#: ``case1_r8`` reads as itself in the Markdown file too.
_MD_SPECIAL = re.compile(r"([\\`*{}\[\]()<>#!|~&@$]|:(?=/)|(?<![A-Za-z0-9])_|_(?![A-Za-z0-9]))")
#: A line's opening list marker (``-``, ``+``, ``1.``) or rule or heading underline (``-``, ``=``).
_LEAD = re.compile(r"^(\d{0,9})([-+=]|(?<=\d)\.)")
#: GitHub's Markdown links a bare ``www.`` name; an escaped dot does not.
_WWW = re.compile(r"(?i)(www)\.")


def _one_line(value) -> str:
    """``value`` as text on one line: line breaks (the Unicode line and paragraph separators too,
    which ``str.splitlines`` breaks at) and other control characters as spaces."""
    text = str(value)
    return "".join(" " if unicodedata.category(ch)[0] == "C" or ch in "\u2028\u2029" else ch for ch in text)


#: C0 and C1 control characters other than tab, line feed and carriage return: a parse error in
#: HTML (a NUL above all, which browsers replace or drop), never text a report shows; a space, as
#: the Markdown writers make them (:func:`md_text`).
_CONTROL = re.compile(r"[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f]")


def html_text(value) -> str:
    """``value`` as HTML text or as an attribute value in quotes (``& < > " '`` escaped; a control
    character such as NUL as a space)."""
    return html.escape(_CONTROL.sub(" ", str(value)), quote=True)


def plot_text(value) -> str:
    """``value`` for a plotly string (title, hover text, legend name, axis title).

    plotly draws a small set of HTML tags in its strings (``<a href>``, ``<span style>``,
    ``<br>``); ``& < >`` become entities, which it draws as the characters themselves.
    """
    return html.escape(str(value), quote=False)


def md_text(value) -> str:
    """``value`` as one line of Markdown text that renders as exactly its characters.

    Each punctuation mark that could open a Markdown construct is backslash-escaped
    (CommonMark: any ASCII punctuation may be), so no link, image, raw HTML, code span, table
    cell break or autolink comes from it; line breaks become spaces, and a list marker, rule or
    heading underline at its start is escaped too (leading spaces, which would open a code block,
    are dropped).
    """
    text = _WWW.sub(r"\1\\.", _MD_SPECIAL.sub(r"\\\1", _one_line(value).lstrip()))
    # what opens a block at a line's start (a list item, a rule, a setext underline): escaped
    # there, for a text that begins a line (indentation, which opens code, is stripped above)
    return _LEAD.sub(r"\1\\\2", text)


def md_code(value) -> str:
    """``value`` as a Markdown code span, or as :func:`md_text` where a code span cannot hold it
    (a backtick, or a ``|`` that would end a table cell)."""
    text = _one_line(value)
    if not text.strip() or "`" in text or "|" in text:
        return md_text(text)
    return f"`{text}`"


#: A link target that is one of the report's own files: a relative path of plain names.
_LOCAL = re.compile(r"[A-Za-z0-9_][A-Za-z0-9_.-]*(/[A-Za-z0-9_][A-Za-z0-9_.-]*)*(#[A-Za-z0-9_-]+)?")


def local_target(target: str) -> str | None:
    """``target`` if it names a file of the report's own folder (``figures/a.png``, ``b.csv#x``),
    else None: no scheme (``javascript:``, ``http:``, ``data:``), no host, no absolute path, no ``..``."""
    target = str(target)
    return target if _LOCAL.fullmatch(target) else None


#: What opens a formula in a spreadsheet when it starts a cell (OWASP's CSV injection page,
#: owasp.org/www-community/attacks/CSV_Injection): ``= + - @``, and tab and carriage return, which
#: some spreadsheets skip before reading the rest as a formula.
_FORMULA_LEAD = ("=", "+", "-", "@", "\t", "\r")


def csv_cell(value) -> str:
    """``value`` as a CSV cell a spreadsheet shows as text: None is empty; a text that starts with
    a formula character (a ``--set`` override, a name ``=HYPERLINK(...)``) gets a leading ``'``, as
    OWASP's rule says. Numbers are written as numbers: a negative one (``-0.5``) is no formula to
    any spreadsheet, and a reader of the CSV must get it back as a number."""
    if value is None:
        return ""
    if isinstance(value, np.generic):  # a numpy number is a number: written as Python's
        value = value.item()
    if isinstance(value, (bool, int, float)):
        return str(value)
    text = str(value)
    return "'" + text if text.startswith(_FORMULA_LEAD) else text


def csv_table(fields: list[str], rows: list[dict]) -> str:
    """A CSV text of ``rows`` (dicts over ``fields``), every cell through :func:`csv_cell`: the one
    writer of every CSV file swarmfield writes."""
    import csv
    import io

    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow([csv_cell(f) for f in fields])
    for row in rows:
        writer.writerow([csv_cell(row.get(f)) for f in fields])
    return buf.getvalue()
