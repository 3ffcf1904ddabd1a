"""The API reference (docs/api/*.md) documents every module that declares its public names."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _documented() -> set[str]:
    found = set()
    for page in (ROOT / "docs" / "api").glob("*.md"):
        found.update(re.findall(r"^::: (swarmfield[\w.]*)\s*$", page.read_text(), flags=re.M))
    return found


def _declaring_all() -> set[str]:
    src = ROOT / "src"
    mods = set()
    for path in (src / "swarmfield").rglob("*.py"):
        if re.search(r"^__all__\s*=", path.read_text(), flags=re.M):
            mods.add(".".join(path.relative_to(src).with_suffix("").parts).removesuffix(".__init__"))
    return mods


def test_every_module_with_all_has_a_reference_entry():
    missing = sorted(_declaring_all() - _documented())
    assert not missing, f"add a '::: module' line to a page of docs/api for: {missing}"


def test_every_reference_entry_is_a_module_of_the_package():
    src = ROOT / "src"
    for module in _documented():
        path = src / Path(*module.split("."))
        assert path.with_suffix(".py").exists() or (path / "__init__.py").exists(), module
