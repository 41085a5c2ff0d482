"""DiffuserSystem wires the config into the diffusion, the loss and the optimizer: every
setting reaches the part that reads it (no training; a tiny system)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import torch

from vdiff.config import load_config
from vdiff.data.normalizers import LimitsNormalizer
from vdiff.diffusion import Conditioning, loss_weights
from vdiff.training.system import DiffuserSystem, lr_factor

OVERRIDES = ["budget=smoke", "maze.horizon=16", "param=eps", "diffusion.n_timesteps=6",
             "diffusion.eta=0.25", "diffusion.clip_denoised=false", "diffusion.loss_type=l1",
             "diffusion.timestep_weighting=min_snr_5", "diffusion.vlb_term=true",
             "diffusion.action_weight=10", "diffusion.discount=0.9", "train.lr=3e-3",
             "train.warmup_steps=4", "train.max_steps=20", "train.lr_schedule=cosine",
             "train.min_lr_ratio=0.1", "train.weight_decay=0.01"]


@pytest.fixture
def system() -> DiffuserSystem:
    torch.manual_seed(0)
    cfg = load_config(OVERRIDES)
    lo = np.array([-1.0, -1.0, 0.4, 0.5, -5.0, -5.0])
    normalizer = LimitsNormalizer(6).fit(np.stack([lo, -lo + np.array([0, 0, 3.6, 3.7, 0, 0])]))
    return DiffuserSystem.from_run_config(cfg, 2, 4, normalizer)


def test_every_diffusion_setting_reaches_the_diffusion(system):
    d = system.cfg.diffusion
    built = system.diffusion
    for field in dataclasses.fields(d):
        if hasattr(built, field.name):
            assert getattr(built, field.name) == getattr(d, field.name), field.name
    assert (built.n_timesteps, built.parameterization, built.eta) == (6, "eps", 0.25)
    assert (built.loss_type, built.timestep_weighting, built.vlb_term) == ("l1", "min_snr_5", True)
    assert built.clip_denoised is False and built.action_dim == 2
    # action_weight and discount go to the loss weights W [H, D]
    np.testing.assert_allclose(system.loss_weights, loss_weights(16, 2, 4, 0.9, 10.0))
    assert system.loss_weights[0, 0] > system.loss_weights[1, 0]  # the first action, x10


def test_the_training_loss_conditions_each_window_on_its_first_and_last_state(system):
    x = torch.randn(3, 16, 6)
    torch.manual_seed(1)
    loss, _ = system._loss({"x": x})
    cond = Conditioning.from_trajectory(x, 2, rows=(0, 15))
    assert cond.mask[:, [0, 15], 2:].all() and not cond.mask[:, 1:15].any()
    assert not cond.mask[..., :2].any()  # states only, never actions
    torch.manual_seed(1)
    expected, _ = system.diffusion.loss(system.model, x, cond, system.loss_weights)
    assert torch.equal(loss, expected)
    torch.manual_seed(1)
    other, _ = system.diffusion.loss(system.model, x, Conditioning.from_trajectory(x, 2, rows=(0, 1)),
                                     system.loss_weights)
    assert not torch.equal(loss, other)  # which rows are conditioned changes the loss


def test_optimizer_follows_the_configured_schedule(system):
    conf = system.configure_optimizers()
    opt, sched = conf["optimizer"], conf["lr_scheduler"]["scheduler"]
    assert isinstance(opt, torch.optim.AdamW) and opt.defaults["weight_decay"] == 0.01
    model_params = {id(p) for p in system.model.parameters()}
    assert {id(p) for g in opt.param_groups for p in g["params"]} == model_params
    rates = []
    for _ in range(25):
        rates.append(opt.param_groups[0]["lr"])
        opt.step()
        sched.step()
    expected = [3e-3 * lr_factor(k, 4, 20, "cosine", 0.1) for k in range(25)]
    np.testing.assert_allclose(rates, expected, rtol=1e-12)
    assert rates[0] == pytest.approx(3e-3 / 4) and rates[4] == pytest.approx(3e-3)
    assert rates[-1] == pytest.approx(3e-4)  # min_lr_ratio 0.1 after max_steps


def test_validation_loss_is_the_mean_over_windows_not_over_batches(monkeypatch):
    """val/loss is torchmetrics' MeanMetric weighted by batch size: a last, smaller batch
    counts for its windows only (and DDP ranks reduce the same way)."""
    import torch

    from vdiff.config import config_to_dict, load_config
    from vdiff.data.normalizers import LimitsNormalizer
    from vdiff.training.system import DiffuserSystem

    cfg = load_config(["budget=smoke"])
    norm = LimitsNormalizer(6).fit(torch.stack([torch.zeros(6), torch.ones(6)]))
    system = DiffuserSystem(config_to_dict(cfg), 2, 4, norm)
    losses = iter([torch.tensor(1.0), torch.tensor(4.0)])
    monkeypatch.setattr(system, "_loss", lambda batch: (next(losses), {}))
    monkeypatch.setattr(system, "log", lambda *args, **kwargs: None)
    system.validation_step({"x": torch.zeros(3, 32, 6)}, 0)
    system.validation_step({"x": torch.zeros(1, 32, 6)}, 1)
    assert system.val_loss.compute().item() == (3 * 1.0 + 1 * 4.0) / 4  # not (1 + 4) / 2
