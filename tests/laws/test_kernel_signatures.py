"""Every compiled kernel under src/swarmfield takes at most 8
positional arguments (grouped into records and tuples, not long lists of scalars), and no two share
a name."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src" / "swarmfield"
MOST = 8


def _kernels(path: Path):
    tree = ast.parse(path.read_text())
    for node in tree.body:
        if isinstance(node, ast.FunctionDef) and any("jit" in ast.unparse(d) for d in node.decorator_list):
            yield node


MODULES = sorted(str(p.relative_to(SRC)) for p in SRC.rglob("*.py") if any(True for _ in _kernels(p)))


def test_the_modules_with_kernels_are_found():
    # the engine, the laws, the safety filter, the vehicles and the metrics all have kernels
    for module in ("engine/batch_kernels.py", "laws/kernels.py", "safety/backup.py", "metrics/swept.py"):
        assert module in MODULES
    assert "dynamics/vehicles/kernels.py" in MODULES
    for module in ("sensing/cells.py", "sensing/k_nearest.py", "sensing/neighbourhood.py"):
        assert module in MODULES


@pytest.mark.parametrize("module", MODULES)
def test_no_compiled_kernel_takes_more_than_8_positional_arguments(module):
    long = {f.name: len(f.args.args) for f in _kernels(SRC / module) if len(f.args.args) > MOST}
    assert not long, f"{module}: {long}"


def test_no_two_compiled_kernels_share_a_name():
    seen: dict[str, str] = {}
    for module in MODULES:
        for f in _kernels(SRC / module):
            assert f.name not in seen, f"{f.name} in {module} and {seen[f.name]}"
            seen[f.name] = module
