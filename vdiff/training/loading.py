"""Rebuild a trained system from a checkpoint alone (no dataset needed), and sample it with
another posterior variance (``with_eta``)."""

from __future__ import annotations

from pathlib import Path

from vdiff.data.normalizers import normalizer_from_state
from vdiff.training.checkpoint import load_checkpoint_dict
from vdiff.training.system import DiffuserSystem, build_diffusion


def planning_weights(ckpt: dict) -> dict:
    """The weights a checkpoint plans with: the EMA weights (Lightning's EMA callback stores
    them as ``state_dict``; the raw training weights sit in ``current_model_state``), or
    the raw weights when the average was never updated (a checkpoint from before
    ``train.ema_start``): checkpoints written before the EMA followed the live weights
    hold the untrained initial weights there."""
    never_averaged = int(ckpt.get("averaging_state", {}).get("n_averaged", 1)) == 0
    if never_averaged and "current_model_state" in ckpt:
        return ckpt["current_model_state"]
    return ckpt["state_dict"]


def load_system(path: str | Path, map_location: str = "cpu") -> DiffuserSystem:
    """The system in eval mode with the weights it plans with (`planning_weights`)."""
    ckpt = load_checkpoint_dict(path, map_location=map_location)
    meta = ckpt.get("vdiff")
    if meta is None or "state_dict" not in ckpt:
        raise ValueError(f"{path}: not a vdiff training checkpoint (no 'vdiff' metadata)")
    state = planning_weights(ckpt)
    norm_state = {k.removeprefix("normalizer."): v for k, v in state.items()
                  if k.startswith("normalizer.")}
    normalizer = normalizer_from_state(meta["normalizer"], norm_state)
    system = DiffuserSystem(meta["config"], meta["action_dim"], meta["obs_dim"], normalizer)
    try:
        system.load_state_dict(state)
    except RuntimeError as err:  # weights of another network than its config describes
        raise ValueError(f"{path}: its weights do not fit the model its config describes "
                         f"({str(err).splitlines()[0]})") from None
    system.checkpoint_meta = {**meta, "global_step": ckpt.get("global_step"), "path": str(path)}
    return system.eval().requires_grad_(False)


def with_eta(system: DiffuserSystem, eta: float) -> DiffuserSystem:
    """``system`` sampling with posterior variance ``eta`` (in place; returns it). Only the
    diffusion's schedule buffers change (non-persistent, derived from T and eta); the
    network and the normalizer stay. The system's config records the new eta, so the
    evaluation's metadata says what was sampled."""
    if not 0.0 <= eta <= 1.0:
        raise ValueError(f"eta must be in [0, 1], got {eta}")
    system.cfg.diffusion.eta = float(eta)
    system.hparams["config"]["diffusion"]["eta"] = float(eta)
    system.diffusion = build_diffusion(system.cfg, system.action_dim).to(system.device)
    return system
