"""Every preset on every maze builds the policy it built before the planner was in parts:
preset_policies.json holds each built policy's settings (``policy_settings.describe``) as
the flat planner built them (commit d0fc3c7, main as it was merged: U-Maze's presets with
their own 8 cold steps and K = 12), on a tiny untrained model of the cpu budget's horizons,
T = 32; Medium's vdiff entry since its own 8 cold steps and K = 12 (commit a3b3efc): those
two settings, and nothing else, moved in it."""

import json
from pathlib import Path

import numpy as np
import pytest
import torch

from vdiff.config import config_to_dict, load_config
from vdiff.config.schema import MAZE_NAMES
from vdiff.data.normalizers import LimitsNormalizer
from vdiff.planning.build import build_policy, on_model
from vdiff.planning.bundle import PlannerBundle

from .policy_settings import describe

HERE = Path(__file__).resolve().parent
EXPECTED = json.loads((HERE / "preset_policies.json").read_text())


@pytest.mark.parametrize("maze", MAZE_NAMES)
@pytest.mark.parametrize("preset", sorted(EXPECTED))
def test_a_preset_builds_the_policy_the_flat_planner_built(preset, maze, monkeypatch):
    monkeypatch.chdir(HERE.parents[1])  # the presets' {dynamics}: the released models
    torch.manual_seed(0)
    cfg = load_config([f"maze={maze}", "budget=cpu", f"planner={preset}",
                       "diffusion.n_timesteps=32", "model.dim=8", "model.dim_mults=[1,2]"])
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    normalizer = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 3.6, 3.7, 0, 0])]))
    bundle = PlannerBundle(config_to_dict(cfg), 2, 4, normalizer).eval()
    policy = build_policy(bundle, on_model(cfg.eval, bundle), seed=0)
    got = json.loads(json.dumps(describe(policy)))
    assert got == EXPECTED[preset][maze], _differences(got, EXPECTED[preset][maze])


def _differences(got, want, at: str = "") -> list[str]:
    """Where two described policies differ, each path with both values."""
    if isinstance(got, dict) and isinstance(want, dict):
        return [d for k in sorted(set(got) | set(want))
                for d in _differences(got.get(k), want.get(k), f"{at}/{k}")]
    return [] if got == want else [f"{at}: {got!r} != {want!r}"]
