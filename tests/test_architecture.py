"""The module contracts of pyproject.toml (docs/architecture.md's layer picture) hold: planning
and evaluation never import the trainers, the diffusion math and the networks are plain torch."""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_the_import_contracts_hold():
    exe = shutil.which("lint-imports", path=str(Path(sys.executable).parent))
    if exe is None:
        pytest.fail("lint-imports is missing: `pip install -e .[dev]` installs import-linter")
    run = subprocess.run([exe, "--no-cache"], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout[-3000:]
    assert run.stdout.count(" KEPT") == 4 and "BROKEN" not in run.stdout, run.stdout[-3000:]


def test_a_planner_loads_and_plans_without_lightning(tmp_path):
    """Importing the planner and evaluating one never loads Lightning (a fresh interpreter)."""
    code = ("import sys; import vdiff.planning, vdiff.evaluation.report; "
            "assert 'lightning' not in sys.modules and 'd3rlpy' not in sys.modules, "
            "sorted(m for m in sys.modules if m.startswith(('lightning', 'd3rlpy')))")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
