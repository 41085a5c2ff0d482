"""A trained planner as plain torch: the temporal U-Net, the diffusion, the normalizer and the
resolved config it was trained with. Planning and evaluation take one of these, never the
trainer: ``load_planner`` rebuilds it from a checkpoint or a released model alone (no
dataset, no Lightning), and the training system hands its own modules over as one
(``DiffuserSystem.as_planner``) for the in-training evaluations."""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from torch import nn

from vdiff.checkpoints import load_checkpoint_dict, planning_weights
from vdiff.config import RunConfig, to_run_config
from vdiff.data.normalizers import normalizer_from_state
from vdiff.diffusion import GaussianDiffusion
from vdiff.models import TemporalUnet


def build_diffusion(cfg: RunConfig, action_dim: int) -> GaussianDiffusion:
    """The diffusion ``cfg.diffusion`` describes (schedule, parameterization, eta, loss)."""
    d = cfg.diffusion
    return GaussianDiffusion(
        action_dim=action_dim,
        n_timesteps=d.n_timesteps,
        parameterization=d.parameterization,
        eta=d.eta,
        clip_denoised=d.clip_denoised,
        loss_type=d.loss_type,
        vlb_term=d.vlb_term,
        timestep_weighting=d.timestep_weighting,
    )


def build_model(cfg: RunConfig, transition_dim: int) -> TemporalUnet:
    """The network ``cfg.model`` describes, checked against the plan horizon."""
    model = TemporalUnet(transition_dim, dim=cfg.model.dim, dim_mults=tuple(cfg.model.dim_mults))
    model.check_horizon(cfg.maze.horizon)
    return model


class PlannerBundle(nn.Module):
    """Model + diffusion + normalizer + config (plain data). Its state dict has the keys of
    the training system's (``model.*``, ``normalizer.*``), so checkpoints load into either.

    ``meta`` says where the weights came from (commit, ``global_step``, ``path``) when
    loaded from a file; it is empty for a bundle made from a system in training."""

    def __init__(self, config: dict[str, Any], action_dim: int, obs_dim: int,
                 normalizer: nn.Module, model: nn.Module | None = None,
                 diffusion: GaussianDiffusion | None = None,
                 meta: dict[str, Any] | None = None) -> None:
        super().__init__()
        self.config = config
        self.cfg = to_run_config(config)
        self.action_dim, self.obs_dim = action_dim, obs_dim
        self.horizon = self.cfg.maze.horizon
        self.model = model if model is not None else build_model(self.cfg, action_dim + obs_dim)
        self.diffusion = diffusion if diffusion is not None else build_diffusion(self.cfg, action_dim)
        self.normalizer = normalizer
        self.meta = dict(meta or {})

    @property
    def device(self) -> torch.device:
        return next(self.model.parameters()).device

    def with_eta(self, eta: float) -> PlannerBundle:
        """The same network and normalizer sampling with posterior variance ``eta``: only
        the diffusion's schedule (derived from T and eta, not stored) is rebuilt; the new
        bundle's config records the eta, so its evaluation says what was sampled."""
        if not 0.0 <= eta <= 1.0:
            raise ValueError(f"eta must be in [0, 1], got {eta}")
        config = copy.deepcopy(self.config)
        config["diffusion"]["eta"] = float(eta)
        diffusion = build_diffusion(to_run_config(config), self.action_dim).to(self.device)
        return PlannerBundle(config, self.action_dim, self.obs_dim, self.normalizer,
                             model=self.model, diffusion=diffusion, meta=self.meta)


def load_planner(path: str | Path, map_location: str = "cpu") -> PlannerBundle:
    """The planner a training checkpoint or a released model holds, in eval mode, with the
    weights it plans with (the EMA; ``planning_weights``)."""
    ckpt = load_checkpoint_dict(path, map_location=map_location)
    meta = ckpt.get("vdiff")
    if meta is None or "state_dict" not in ckpt:
        raise ValueError(f"{path}: not a vdiff training checkpoint (no 'vdiff' metadata)")
    state = planning_weights(ckpt)
    norm_state = {k.removeprefix("normalizer."): v for k, v in state.items()
                  if k.startswith("normalizer.")}
    normalizer = normalizer_from_state(meta["normalizer"], norm_state)
    bundle = PlannerBundle(meta["config"], meta["action_dim"], meta["obs_dim"], normalizer,
                           meta={**meta, "global_step": ckpt.get("global_step"),
                                 "path": str(path)})
    try:
        bundle.load_state_dict(state)
    except RuntimeError as err:  # weights of another network than its config describes
        raise ValueError(f"{path}: its weights do not fit the model its config describes "
                         f"({str(err).splitlines()[0]})") from None
    return bundle.eval().requires_grad_(False)
