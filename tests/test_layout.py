"""The package's layout rule that import-linter does not check: no module of the package is imported
inside a function, except by the command line (docs/architecture.md says why)."""

from __future__ import annotations

import ast
from pathlib import Path

PACKAGE = Path(__file__).resolve().parents[1] / "src" / "swarmfield"
#: Where an import inside a function is the point: each command imports what it calls when it runs
#: (a fast start), and ``__main__`` imports the CLI where a Ctrl-C during that import is caught.
LAZY = ("cli/", "__main__.py")


def _function_level_imports(source: str) -> list[tuple[int, str]]:
    found = []
    for fn in ast.walk(ast.parse(source)):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef)):
            for node in ast.walk(fn):
                if isinstance(node, ast.ImportFrom) and (node.module or "").split(".")[0] == "swarmfield":
                    found.append((node.lineno, node.module))
                elif isinstance(node, ast.Import):
                    found += [(node.lineno, a.name) for a in node.names if a.name.split(".")[0] == "swarmfield"]
    return found


def test_no_module_of_the_package_is_imported_inside_a_function():
    found = []
    for path in sorted(PACKAGE.rglob("*.py")):
        rel = path.relative_to(PACKAGE).as_posix()
        if rel.startswith(LAZY):
            continue
        found += [f"{rel}:{line}: {module}" for line, module in _function_level_imports(path.read_text())]
    assert not found, "import these at the top of their module:\n" + "\n".join(found)


def test_the_check_finds_an_import_inside_a_function():
    source = "import numpy\n\ndef f():\n    from swarmfield.engine.run import simulate\n    import numpy.linalg\n"
    assert _function_level_imports(source) == [(4, "swarmfield.engine.run")]
