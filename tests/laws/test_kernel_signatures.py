"""The compiled kernels of the laws, the safety filter and the neighbour searches take at most 8 positional arguments
(grouped into records and tuples, not long lists of scalars), and no two share a name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "swarmfield"
MODULES = [
    "laws/kernels.py",
    "safety/backup.py",
    "safety/backup_indexed.py",
    "safety/pairwise.py",
]
MOST = 8


def _kernels(path: Path):
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and any("njit" in ast.unparse(d) for d in node.decorator_list):
            yield node


@pytest.mark.parametrize("module", MODULES)
def test_no_compiled_kernel_takes_more_than_8_positional_arguments(module):
    long = {f.name: len(f.args.args) for f in _kernels(SRC / module) if len(f.args.args) > MOST}
    assert not long, f"{module}: {long}"


def test_no_two_compiled_kernels_of_these_modules_share_a_name():
    seen: dict[str, str] = {}
    for module in MODULES:
        for f in _kernels(SRC / module):
            assert f.name not in seen, f"{f.name} in {module} and {seen[f.name]}"
            seen[f.name] = module


#: The neighbour searches (their own list: other modules' lists grow beside it).
SENSING_MODULES = [
    "sensing/cells.py",
    "sensing/k_nearest.py",
]


@pytest.mark.parametrize("module", SENSING_MODULES)
def test_no_compiled_search_kernel_takes_more_than_8_positional_arguments(module):
    kernels = list(_kernels(SRC / module))
    assert kernels, f"{module}: no compiled kernel found"  # the test reads the module it means to
    long = {f.name: len(f.args.args) for f in kernels if len(f.args.args) > MOST}
    assert not long, f"{module}: {long}"


def test_no_two_compiled_search_kernels_share_a_name():
    seen: dict[str, str] = {}
    for module in SENSING_MODULES:
        for f in _kernels(SRC / module):
            assert f.name not in seen, f"{f.name} in {module} and {seen[f.name]}"
            seen[f.name] = module
