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
    """Loading a released planner and evaluating it (one episode) never loads Lightning,
    d3rlpy, Optuna or the trainers (a fresh interpreter)."""
    code = ("import sys; from vdiff.evaluation.report import evaluate_checkpoint; "
            "r = evaluate_checkpoint('releases/cpu/umaze/vd/seed0.safetensors', episodes=1, "
            "progress=False); assert len(r.returns) == 1, r.returns; "
            "bad = sorted(m for m in sys.modules if m.startswith(('lightning', 'd3rlpy', "
            "'optuna', 'vdiff.training', 'vdiff.baselines', 'vdiff.dynamics.train'))); "
            "assert not bad, bad")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr[-3000:]
