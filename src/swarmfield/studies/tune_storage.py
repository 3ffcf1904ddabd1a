"""Where a tune's optuna study lives: a storage URL (redacted whenever shown), a study file's SQLite
file kept inside ``--out``, in-memory databases refused (a tune must be resumable), and a resumed
tune's storage checked to still hold its study."""

from __future__ import annotations

import fnmatch
from pathlib import Path
from urllib.parse import unquote

from swarmfield.errors import ScenarioError, one_line
from swarmfield.studies.sweep import STUDY_NAMES, STUDY_PLOTS

__all__ = ["redact", "redact_text", "sqlite_file", "refuse_memory", "file_storage", "sqlite_damage", "check_resumable"]


def sqlite_file(url: str) -> Path | None:
    """The database file of a ``sqlite:///PATH`` storage URL (None for other storages)."""
    if not url.startswith("sqlite:///"):
        return None
    rest = url[len("sqlite:///") :].split("?", 1)[0]
    return Path(rest) if rest and rest != ":memory:" else None


#: Query parameters that carry a password in database URLs (libpq's ``password``, ODBC's ``pwd``,
#: MySQL drivers' ``passwd``): masked as the userinfo password is.
_SECRET_PARAMS = ("password", "passwd", "pwd")


def _split_secrets(url: str) -> tuple[str, list[str]]:
    """``url`` with every password masked, and the passwords found.

    The userinfo password runs from the first ``:`` after the user name to the *last* ``@`` before
    the query: SQLAlchemy's ``make_url`` reads ``[^@]*`` as the password, so ``bob:s3:cr/et@h`` has
    the password ``s3:cr/et``, and a password holding ``@`` (``se@cret``) is masked whole."""
    scheme, sep, rest = url.partition("://")
    if not sep:
        return url, []
    found: list[str] = []
    head, qsep, query = rest.partition("?")
    userinfo, at, host = head.rpartition("@")
    if at:
        user, colon, password = userinfo.partition(":")
        if colon and "/" not in user and password:
            found.append(password)
            head = f"{user}:***@{host}"
    if qsep:
        fragment = ""
        if "#" in query:
            query, fragment = query.split("#", 1)
            fragment = "#" + fragment
        params = []
        for item in query.split("&"):
            key, eq, value = item.partition("=")
            if eq and unquote(key).strip().lower() in _SECRET_PARAMS and value:
                found.append(value)
                found.append(unquote(value))
                item = f"{key}=***"
            params.append(item)
        head = head + "?" + "&".join(params) + fragment
    return f"{scheme}://{head}", found


def redact(url: str) -> str:
    """``url`` with its passwords replaced by ``***``, never printed: the userinfo's
    (``scheme://user:PASSWORD@host``, whatever the password holds) and query parameters
    ``password``, ``passwd`` and ``pwd``."""
    return _split_secrets(str(url))[0]


def redact_text(text: str, url: str) -> str:
    """``text`` (a driver's error message) with ``url`` redacted and each of its passwords masked
    wherever the message repeats it."""
    masked, found = _split_secrets(str(url))
    text = str(text).replace(str(url), masked)
    for secret in sorted(set(found), key=len, reverse=True):
        if len(secret) >= 2:  # a one-character password would mask every such letter: the URL is masked already
            text = text.replace(secret, "***")
    return text


def refuse_memory(url: str | None, field: str) -> None:
    """Refuse an in-memory SQLite storage (``sqlite://``, ``sqlite:///:memory:``): a tune is resumed
    from its storage (a killed one, or a rerun for more trials), and memory is gone when it exits."""
    if url is None or not url.split(":", 1)[0].lower().startswith("sqlite"):
        return
    head, sep, rest = url.partition(":///")
    name = rest.split("?", 1)[0]
    if not sep or name == ":memory:" or "mode=memory" in url.lower():
        raise ScenarioError(
            field,
            f"{redact(url)!r} is an in-memory database, gone when tune exits: a tune must be resumable; "
            "name a file (sqlite:///NAME.db)",
        )


def file_storage(url: str, out: Path) -> str:
    """A study file's ``tune.storage``: a SQLite file is a file name inside ``--out`` (a study file never
    decides where on disk a tune writes: other paths come from ``--storage``); a server's URL as given."""
    scheme = url.split(":", 1)[0].lower()
    if not scheme.startswith("sqlite"):
        return url
    head, sep, rest = url.partition(":///")
    name = rest.split("?", 1)[0]
    if not sep or name == ":memory:":
        return url
    if not name or "/" in name or "\\" in name or name in (".", ".."):
        raise ScenarioError(
            "tune.storage",
            f"a study file's SQLite storage is a file name, kept inside --out (got {redact(url)!r}); "
            "give another path with --storage",
        )
    # tune's own files in --out (the lock, _study.json, best.yaml, ...): a database under one of their
    # names is written over, or cannot be opened, and the study is lost; optuna.db is the default database
    if name != "optuna.db" and (
        name in STUDY_PLOTS or any(fnmatch.fnmatchcase(name, pattern) for pattern in STUDY_NAMES)
    ):
        raise ScenarioError(
            "tune.storage",
            f"{name!r} is a file tune itself writes in --out; name the database otherwise (e.g. tune.db)",
        )
    return f"{head}:///{(out / name).resolve()}" + rest[len(name) :]


def sqlite_damage(db: Path, name: str) -> str | None:
    """Why the SQLite file ``db`` cannot hold a tune's study ``name`` any more (None: it can).

    Read-only, before optuna opens it: optuna makes the tables a database lacks, so an emptied file
    or a dropped table would otherwise be a fresh study, the earlier trials silently gone."""
    import sqlite3

    if not db.is_file():
        return "it is missing"
    if db.stat().st_size == 0:
        return "it is empty"
    try:
        con = sqlite3.connect(f"file:{db}?mode=ro", uri=True)
        try:
            tables = {r[0] for r in con.execute("SELECT name FROM sqlite_master WHERE type = 'table'")}
            lacking = sorted({"studies", "trials", "trial_values", "trial_params", "alembic_version"} - tables)
            if lacking:
                return f"it has no {', '.join(lacking)} table"
            if not con.execute("SELECT 1 FROM studies WHERE study_name = ?", (name,)).fetchone():
                return f"it holds no study {name!r}"
        finally:
            con.close()
    except sqlite3.Error as exc:
        return f"it is not a whole SQLite database ({one_line(str(exc), 120)})"
    return None


def check_resumable(optuna, url: str, db: Path | None, name: str, out: Path, label: str = "tune.storage") -> None:
    """Refuse, in one line, a storage that no longer holds the study ``out`` was started with."""
    if db is not None:
        why = sqlite_damage(db, name)
    else:
        try:
            why = None if name in optuna.get_all_study_names(storage=url) else f"it holds no study {name!r}"
        except Exception:  # noqa: BLE001 - a storage optuna cannot open: said when it is opened
            why = None
    if why is not None:
        raise ScenarioError(
            label,
            f"{redact(url)} no longer holds the trials of the tune in {out} ({why}); restore it, "
            "or run the same command with --force to start over",
        )
