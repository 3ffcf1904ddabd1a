"""``import swarmfield; swarmfield.simulate(...)`` loads no presentation package.

The engine takes its observers and its progress display through protocols of its own
(``swarmfield.engine.progress``), so a library run never imports rich, plotly, matplotlib or
imageio. Each check runs in a fresh interpreter: this test process has imported them already.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

SRC = Path(__file__).resolve().parents[2] / "src"
PRESENTATION = {"rich", "plotly", "matplotlib", "imageio", "imageio_ffmpeg"}

RUN = (
    "import swarmfield, sys; "
    "scn = swarmfield.load_scenario('case1', overrides=['duration=0.05', 'dt=0.01']); "
    "swarmfield.simulate(scn, progress=__import__('swarmfield.engine.progress', fromlist=['SILENT']).SILENT); "
    "{extra}"
    "print(sorted(m for m in sys.modules if m.split('.')[0] in {names!r}))"
)


def _loaded(extra: str = "") -> list[str]:
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([str(SRC), os.environ.get("PYTHONPATH", "")])}
    code = RUN.format(extra=extra, names=PRESENTATION)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=120)
    assert out.returncode == 0, out.stderr
    return ast.literal_eval(out.stdout.strip().splitlines()[-1])


def test_a_library_run_imports_no_presentation_package():
    assert _loaded() == []


@pytest.mark.parametrize(
    "module,package", [("swarmfield.view.progress", "rich"), ("swarmfield.view.plots", "matplotlib")]
)
def test_the_check_sees_a_presentation_import(module, package):
    # the same check after importing a view module: it must name that module's package
    assert package in {m.split(".")[0] for m in _loaded(f"import {module}; ")}
