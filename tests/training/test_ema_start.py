"""EMA before train.ema_start follows the live weights: a `cpu`-budget checkpoint taken before
the average starts plans with what training reached (its own file: among the suite's longest
tests, it gets a worker of its own under `make test`'s one-file-per-worker split)."""

from __future__ import annotations

import lightning as L
import numpy as np
import pytest
import torch

from vdiff.checkpoints import load_checkpoint_dict
from vdiff.config import load_config
from vdiff.planning.bundle import load_planner
from vdiff.training.train import train


@pytest.mark.slow
def test_a_step_500_checkpoint_of_the_cpu_budget_plans_like_its_live_weights(tmp_path, data_dir):
    """The `cpu` budget's U-Net and EMA schedule (decay 0.998 from step 1,000): its step-500
    checkpoint plans exactly as its live weights do, not as the untrained initial weights
    Lightning's averaged copy would hold (the data: a small generated U-Maze set)."""
    from vdiff.planning.planner import Planner
    from vdiff.training.train import run_dir

    cfg = load_config(["budget=cpu", f"run_dir={tmp_path / 'runs'}", "train.progress=false",
                       "data.generate_steps=20000", "train.max_steps=500", "train.ckpt_every=250",
                       "train.batch_size=4",  # the budget's network and EMA, 8x cheaper steps
                       "train.val_every=1000", "train.num_threads=1", "eval.enabled=false",
                       "eval.final_episodes=0"])
    assert (cfg.train.ema_start, cfg.train.ema_decay, cfg.model.dim) == (1000, 0.998, 32)

    class Initial(L.Callback):  # the weights Lightning's averaged copy would still hold
        def on_train_start(self, trainer, pl_module) -> None:
            self.weights = {f"model.{k}": v.clone() for k, v in pl_module.model.state_dict().items()}

    initial = Initial()
    train(cfg, extra_callbacks=[initial])
    ckpt = run_dir(cfg) / "checkpoints" / "step00000500.ckpt"
    saved = load_checkpoint_dict(ckpt)
    live = saved["current_model_state"]
    weights = [k for k in live if k.startswith("model.") and k.endswith(".weight")]
    # the averaged copy (what validation swaps in) is the live weights, not the initial ones
    assert all(torch.equal(saved["state_dict"][k], live[k]) for k in weights)
    assert max((live[k] - initial.weights[k]).abs().max().item() for k in weights) > 1e-3

    def plans(bundle):
        planner = Planner(bundle.diffusion, bundle.model, bundle.normalizer, bundle.horizon,
                          bundle.action_dim, bundle.obs_dim, sampling_steps=8)
        start = np.array([[1.0, 1.0, 0.0, 0.0], [3.0, 1.0, 0.5, -0.5]])
        goal = np.array([[3.0, 3.0], [1.0, 3.0]])
        return planner.plan(start, goal, k=2, generator=torch.Generator().manual_seed(7))

    checkpoint, with_live, untrained = (load_planner(ckpt) for _ in range(3))
    with_live.load_state_dict({**with_live.state_dict(), **{k: v for k, v in live.items() if k.startswith("model.")}})
    untrained.load_state_dict({**untrained.state_dict(), **initial.weights})
    ours = plans(checkpoint)
    np.testing.assert_array_equal(ours, plans(with_live))
    assert np.abs(ours - plans(untrained)).max() > 0.1
