"""Reference check (issue 39 item 1): jannerm/diffuser's own GaussianDiffusion + TemporalUnet
against vdiff's Diffuser column, at equal optimizer steps, on Medium at H = 256, on the same
training windows, with the same settings, so that only the implementation differs.

What it measures, at every ``every`` optimizer steps of each side: the mean training loss
of the interval, two probe losses of the EMA weights (the x0 MSE, conditioned entries
excluded, mean over B*H*D: the training loss of both codes, on 256 held-out validation
windows and 256 training windows at t and noise drawn once from seed 0, the same tensors
for both implementations) and, at every ``eval_every`` steps, the open-loop score of the
EMA weights through vdiff's evaluator (20 episodes, evaluation seed 1, all T = 256
denoising steps on both sides: the reference plans with its own ``conditional_sample``,
``{0: start, H-1: goal}``, inside ``OpenLoopPlannerPolicy`` + ``vdiff.evaluation.runner``).

Obtaining the reference (never vendored; nothing of it is copied here)::

    # the `fetch` tool's mirror of github:jannerm/diffuser, branch maze2d, commit 13b4d404
    mkdir -p /work/scratch/diffuser
    git --git-dir=/work/.mirror/jannerm+diffuser/repo archive maze2d | tar -x -C /work/scratch/diffuser
    .venv/bin/pip install einops   # the reference needs it; vdiff does not (not in pyproject)

Its package ``__init__`` files import gym / mujoco_py / rendering code that training does
not use, so the script registers ``diffuser``, ``diffuser.models`` and ``diffuser.utils`` as
bare packages and imports only ``diffuser.models.{helpers, temporal, diffusion}`` and
``diffuser.utils.{progress, arrays, training}`` (``training`` for its ``EMA`` class).

Settings: both sides run the `cpu` budget's Diffuser column on Medium as ``vdiff config
maze=medium variant=diffuser budget=cpu`` resolves it: H = 256, T = 256, x0-prediction,
L2, action weight 1, clip_denoised, dim 32, dim_mults (1, 2, 4), batch 32, AdamW lr 5e-4
(weight decay 0), 500 warm-up steps then cosine to 5 % at the column's 6,000 steps, grad
clip 1.0, EMA 0.998 every step from step 1,000 (the live weights copied in before). Where
the reference's maze2d config differs (dim_mults (1, 4, 8), Adam lr 2e-4 constant, no clip,
gradient_accumulate_every 2, EMA 0.995 every 10 steps from 2,000) ours is used: the
reference's network and diffusion are built with ours, and its training loop here is
twenty lines that apply our optimizer, schedule, clip and EMA steps to its
``GaussianDiffusion.loss`` (its own t and noise draws, its own q_sample, conditioning and
WeightedL2), on the batches of vdiff's own ``RandomBatchSampler`` (seed 0: the same window
indices, batch for batch, as our run). ``steps=N`` stops both at N steps without changing
the schedule (the column's 6,000-step cosine). Left different: the initial weights (each
code's own constructor: same distributions, different draws) and the t / noise draws.

Modes (``mode=``):

- ``check``: same weights in both networks (the reference's copied into vdiff's
  TemporalUnet); compares the schedules, the network output, the loss at the same t and
  noise and one reverse step. Writes ``<out>/equivalence.json``.
- ``ref``: trains the reference as above. Writes ``<out>/reference.json``.
- ``ours``: trains vdiff's Diffuser column through ``vdiff.training.train.train`` (the
  code ``vdiff train`` runs), with a callback that records the same quantities at each
  validation (vdiff's PlanningEvalCallback gives the score). Writes ``<out>/ours.json``.
- ``plot``: ``<out>/curves.png`` and the README's table (printed).

Commands (one thread each, ``OMP_NUM_THREADS=1``; the committed curves ran one after the
other, see results/reference_diffuser/README.md)::

    python benchmarks/reference_diffuser.py mode=check ref=/work/scratch/diffuser
    python benchmarks/reference_diffuser.py mode=ref ref=/work/scratch/diffuser steps=2000 every=250 eval_every=1000
    python benchmarks/reference_diffuser.py mode=ours ref=/work/scratch/diffuser steps=2000 every=250 eval_every=1000
    python benchmarks/reference_diffuser.py mode=plot
"""

from __future__ import annotations

import importlib
import json
import math
import sys
import time
import types
from collections import namedtuple
from pathlib import Path

import numpy as np
import torch

OUT = Path("results/reference_diffuser")
#: the reference's item layout (diffuser.datasets.sequence.Batch; that module imports d4rl)
Batch = namedtuple("Batch", "trajectories conditions")
PROBE_N = 256  # windows per probe set

#: vdiff's Diffuser column on Medium at the `cpu` budget (H 256, T 256, x0), evaluated with
#: all 256 denoising steps (the reference's sampler has no stride) on held-out episodes
OURS_OVERRIDES = [
    "maze=medium", "variant=diffuser", "budget=cpu",
    "train.num_threads=1", "train.progress=false",
    "eval.seed=1", "eval.episodes=20", "eval.sampling_steps=256", "eval.also=[]",
    "eval.final_episodes=0", "eval.figure=false",
]


def parse(argv: list[str]) -> dict[str, str]:
    return dict(a.split("=", 1) for a in argv)


def import_reference(ref: str):
    """(helpers, temporal, diffusion, training) modules of the reference at ``ref``."""
    root = Path(ref).resolve()
    for name, sub in (("diffuser", ""), ("diffuser.models", "models"), ("diffuser.utils", "utils")):
        pkg = types.ModuleType(name)  # bare package: its __init__ imports gym / mujoco_py
        pkg.__path__ = [str(root / "diffuser" / sub)]
        sys.modules[name] = pkg
    progress = importlib.import_module("diffuser.utils.progress")
    utils = sys.modules["diffuser.utils"]
    utils.Progress, utils.Silent = progress.Progress, progress.Silent  # what the sampler calls
    arrays = importlib.import_module("diffuser.utils.arrays")
    utils.to_np = arrays.to_np
    helpers = importlib.import_module("diffuser.models.helpers")
    temporal = importlib.import_module("diffuser.models.temporal")
    diffusion = importlib.import_module("diffuser.models.diffusion")
    training = importlib.import_module("diffuser.utils.training")
    return helpers, temporal, diffusion, training


def run_config(extra: list[str] = ()):
    from vdiff.config.loading import load_config

    return load_config([*OURS_OVERRIDES, *extra])


def datamodule(cfg):
    from vdiff.data.datamodule import Maze2DDataModule
    from vdiff.training.train import dataset_path

    data = Maze2DDataModule(
        path=dataset_path(cfg), horizon=cfg.maze.horizon, normalizer=cfg.data.normalizer,
        batch_size=cfg.train.batch_size, val_fraction=cfg.data.val_fraction, seed=cfg.seed,
        num_workers=cfg.data.num_workers, maze=cfg.maze.name,
        segmentation=cfg.data.segmentation, batches_multiple_of=cfg.train.accumulate_grad_batches,
        arrival=cfg.data.arrival)
    data.setup("fit")
    return data


def probe_sets(data, n_timesteps: int) -> dict[str, dict[str, torch.Tensor]]:
    """Fixed windows, t and noise (seed 0) for the val and train probes, shared by both."""
    g = torch.Generator().manual_seed(0)
    out = {}
    for name, ds in (("val", data.val_set), ("train", data.train_set)):
        idx = torch.randperm(len(ds), generator=g)[:PROBE_N].numpy()
        x = ds[np.sort(idx)]["x"]
        t = torch.randint(0, n_timesteps, (len(x),), generator=g)
        noise = torch.randn(x.shape, generator=g)
        out[name] = {"x": x, "t": t, "noise": noise}
    return out


def ref_cond(x: torch.Tensor, action_dim: int) -> dict[int, torch.Tensor]:
    return {0: x[:, 0, action_dim:], x.shape[1] - 1: x[:, -1, action_dim:]}  # GoalDataset


@torch.no_grad()
def ref_probe(diff, p: dict[str, torch.Tensor], action_dim: int, batch: int = 64) -> float:
    """The reference's p_losses at the given t and noise (its own q_sample, conditioning
    and WeightedL2), batch-averaged."""
    from diffuser.models.helpers import apply_conditioning

    total = 0.0
    for i in range(0, len(p["x"]), batch):
        x, t, noise = p["x"][i:i + batch], p["t"][i:i + batch], p["noise"][i:i + batch]
        cond = ref_cond(x, action_dim)
        x_noisy = apply_conditioning(diff.q_sample(x, t, noise), cond, action_dim)
        recon = apply_conditioning(diff.model(x_noisy, cond, t), cond, action_dim)
        loss, _ = diff.loss_fn(recon, x)
        total += float(loss) * len(x)
    return total / len(p["x"])


@torch.no_grad()
def ours_probe(system, p: dict[str, torch.Tensor], batch: int = 64) -> float:
    total = 0.0
    for i in range(0, len(p["x"]), batch):
        x = p["x"][i:i + batch]
        loss, _ = system.diffusion.loss(system.model, x, system.conditioning(x), system.loss_weights,
                                        t=p["t"][i:i + batch], noise=p["noise"][i:i + batch])
        total += float(loss) * len(x)
    return total / len(p["x"])


def build_reference(temporal, diffusion, cfg, action_dim: int, obs_dim: int):
    """The reference's TemporalUnet + GaussianDiffusion with the run's settings (for the
    Diffuser column: T 256, x0, l2, action weight 1, discount 1, clip, dim 32, (1, 2, 4))."""
    d = cfg.diffusion
    if d.parameterization not in ("x0", "eps") or d.vlb_term or d.timestep_weighting != "none":
        raise ValueError("the reference has x0 and eps only, without VLB or timestep weights")
    model = temporal.TemporalUnet(horizon=cfg.maze.horizon, transition_dim=action_dim + obs_dim,
                                  cond_dim=obs_dim, dim=cfg.model.dim,
                                  dim_mults=tuple(cfg.model.dim_mults))
    return diffusion.GaussianDiffusion(model, cfg.maze.horizon, obs_dim, action_dim,
                                       n_timesteps=d.n_timesteps, loss_type=d.loss_type,
                                       clip_denoised=d.clip_denoised,
                                       predict_epsilon=d.parameterization == "eps",
                                       action_weight=d.action_weight, loss_discount=d.discount,
                                       loss_weights=None)


# ----------------------------------------------------------------------------- planning
class ReferencePlanner:
    """The reference's conditional_sample as a vdiff planner (plan / plan_conditioned /
    goal_state / horizon / action_dim / obs_dim), vdiff's normalizer on both sides."""

    def __init__(self, diff, normalizer, horizon: int, action_dim: int, obs_dim: int):
        from vdiff.planning.planner import Planner

        # vdiff's Planner only for (un)normalizing states and plans; sampling is the reference's
        self._norm = Planner(None, None, normalizer, horizon, action_dim, obs_dim, device="cpu")
        self.diff, self.horizon = diff, horizon
        self.action_dim, self.obs_dim = action_dim, obs_dim
        self.goal_state = self._norm.goal_state

    def plan(self, start, goal_xy, k: int = 1, generator=None):
        states = {0: np.asarray(start)[:, :self.obs_dim], self.horizon - 1: self.goal_state(goal_xy)}
        return self.plan_conditioned(states, k=k, generator=generator)

    def plan_conditioned(self, states, k: int = 1, generator=None, **_):
        if k != 1:
            raise ValueError("the reference planner plans one candidate per episode")
        cond = {int(r) % self.horizon: self._norm.normalize_states(s).float() for r, s in states.items()}
        if generator is not None:  # the reference draws from the global RNG: seed it from ours
            torch.manual_seed(int(torch.randint(0, 2**31 - 1, (1,), generator=generator)))
        with torch.no_grad():
            x = self.diff.conditional_sample(cond, verbose=False)  # [N, H, D] normalized
        n = x.shape[0]
        return self._norm.unnormalize_plans(x).reshape(n, 1, self.horizon, -1).numpy()


def evaluate_reference(diff, data, cfg, episodes: int, seed: int) -> dict:
    from vdiff.evaluation.runner import evaluate
    from vdiff.planning.policy import OpenLoopPlannerPolicy

    planner = ReferencePlanner(diff, data.normalizer, cfg.maze.horizon, data.action_dim, data.obs_dim)
    policy = OpenLoopPlannerPolicy(planner, generator=torch.Generator().manual_seed(seed))
    result = evaluate(policy, cfg.maze.name, episodes=episodes, seed=seed, progress=False)
    return dict(result.summary)


def point(step, train_loss, probes, summary, seconds, eval_seconds) -> dict:
    """One row of a curve; ``summary`` (the open-loop evaluation) may be None."""
    row = {"step": int(step), "train_loss": train_loss, "val_loss": probes["val"],
           "train_probe_loss": probes["train"], "score": None, "score_se": None, "success": None,
           "train_seconds": round(seconds, 1), "eval_seconds": round(eval_seconds, 1)}
    if summary is not None:
        row.update(score=float(summary["score_mean"]), score_se=float(summary["score_se"]),
                   success=float(summary["success_rate"]))
    return row


def write(path: Path, obj) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(obj, indent=2) + "\n")


def commit() -> str:
    from vdiff.provenance import git_commit

    return git_commit()


# ----------------------------------------------------------------------------- modes
def mode_check(args) -> None:
    """Same weights in both networks: schedules, outputs, loss and a reverse step agree?"""
    helpers, temporal, diffusion, _ = import_reference(args["ref"])
    from vdiff.training.system import DiffuserSystem

    torch.manual_seed(0)
    cfg = run_config()
    data = datamodule(cfg)
    a, o = data.action_dim, data.obs_dim
    ref = build_reference(temporal, diffusion, cfg, a, o)
    ours = DiffuserSystem.from_run_config(cfg, a, o, data.normalizer)
    n_ref = sum(p.numel() for p in ref.model.parameters())
    n_ours = sum(p.numel() for p in ours.model.parameters())
    load_reference_weights(ours.model, ref.model)
    x = data.val_set[np.arange(16) * 7]["x"]
    t = torch.arange(16) * 16
    noise = torch.randn(x.shape, generator=torch.Generator().manual_seed(1))
    cond = ref_cond(x, a)
    x_noisy = helpers.apply_conditioning(ref.q_sample(x, t, noise), cond, a)
    with torch.no_grad():
        out_ref = ref.model(x_noisy, cond, t)
        out_ours = ours.model(x_noisy, t)
        p = {"x": x, "t": t, "noise": noise}
        loss_ref, loss_ours = ref_probe(ref, p, a), ours_probe(ours, p)
        mean_ref, _, logv_ref = ref.p_mean_variance(x_noisy.clone(), cond, t)
        step_ours = ours.diffusion.p_mean_variance(ours.model, x_noisy.clone(), t)
    res = {
        "reference_commit": "13b4d404bdbd9d0d74c08d5a51ee39f84e765830", "vdiff_commit": commit(),
        "params_reference": n_ref, "params_ours": n_ours,
        "betas_max_abs_diff": float((ref.betas.double() - ours.diffusion.betas.double()).abs().max()),
        "abar_max_abs_diff": float((ref.alphas_cumprod.double()
                                    - ours.diffusion.alphas_cumprod.double()).abs().max()),
        "posterior_var_max_abs_diff": float((ref.posterior_variance.double()
                                             - ours.diffusion.posterior_variance.double()).abs().max()),
        "loss_weights_max_abs_diff": float((ref.loss_fn.weights - ours.loss_weights).abs().max()),
        "output_max_abs_diff": float((out_ref - out_ours).abs().max()),
        "output_max_abs": float(out_ref.abs().max()),
        "loss_reference": loss_ref, "loss_ours": loss_ours,
        "reverse_mean_max_abs_diff": float((mean_ref - step_ours.mean).abs().max()),
        "reverse_logvar_max_abs_diff": float((logv_ref - step_ours.log_variance).abs().max()),
        "train_windows": len(data.train_set), "val_windows": len(data.val_set),
    }
    print(json.dumps(res, indent=2))
    write(Path(args.get("out", OUT)) / "equivalence.json", res)


def load_reference_weights(ours_model, ref_model) -> None:
    """Copy the reference TemporalUnet's weights into vdiff's (its per-block time Linear
    layers stacked into vdiff's one fused time_proj)."""
    r, sd = ref_model, {}

    def block(dst: str, src) -> None:
        for i, name in ((0, "block1"), (1, "block2")):
            sd[f"{dst}.{name}.conv.weight"] = src.blocks[i].block[0].weight
            sd[f"{dst}.{name}.conv.bias"] = src.blocks[i].block[0].bias
            sd[f"{dst}.{name}.norm.weight"] = src.blocks[i].block[2].weight
            sd[f"{dst}.{name}.norm.bias"] = src.blocks[i].block[2].bias
        if not isinstance(src.residual_conv, torch.nn.Identity):
            sd[f"{dst}.residual.weight"] = src.residual_conv.weight
            sd[f"{dst}.residual.bias"] = src.residual_conv.bias
        projs.append(src.time_mlp[1])

    projs: list = []
    for i, (b1, b2, down) in enumerate(r.downs):
        block(f"downs.{i}.0", b1)
        block(f"downs.{i}.1", b2)
        if not isinstance(down, torch.nn.Identity):
            sd[f"downs.{i}.2.weight"], sd[f"downs.{i}.2.bias"] = down.conv.weight, down.conv.bias
    block("mid1", r.mid_block1)
    block("mid2", r.mid_block2)
    for i, (b1, b2, up) in enumerate(r.ups):
        block(f"ups.{i}.0", b1)
        block(f"ups.{i}.1", b2)
        sd[f"ups.{i}.2.weight"], sd[f"ups.{i}.2.bias"] = up.conv.weight, up.conv.bias
    for j in (1, 3):
        sd[f"time_mlp.{j}.weight"], sd[f"time_mlp.{j}.bias"] = r.time_mlp[j].weight, r.time_mlp[j].bias
    sd["final.0.conv.weight"], sd["final.0.conv.bias"] = r.final_conv[0].block[0].weight, r.final_conv[0].block[0].bias
    sd["final.0.norm.weight"], sd["final.0.norm.bias"] = r.final_conv[0].block[2].weight, r.final_conv[0].block[2].bias
    sd["final.1.weight"], sd["final.1.bias"] = r.final_conv[1].weight, r.final_conv[1].bias
    sd["time_proj.weight"] = torch.cat([p.weight for p in projs], 0)
    sd["time_proj.bias"] = torch.cat([p.bias for p in projs], 0)
    ours_model.load_state_dict({k: v.detach().clone() for k, v in sd.items()}, strict=True)


def mode_ref(args) -> None:
    """The reference's GaussianDiffusion + TemporalUnet trained with our optimizer, schedule,
    clip and EMA steps on our batches (module docstring)."""
    import copy
    import functools

    from vdiff.training.system import lr_factor

    _, temporal, diffusion, training = import_reference(args["ref"])
    torch.set_num_threads(1)
    steps, every = int(args.get("steps", 2000)), int(args.get("every", 500))
    eval_every = int(args.get("eval_every", every))
    episodes, eval_seed = int(args.get("episodes", 20)), int(args.get("eval_seed", 1))
    cfg = run_config()
    t = cfg.train
    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    data = datamodule(cfg)
    a, o = data.action_dim, data.obs_dim
    diff = build_reference(temporal, diffusion, cfg, a, o)
    ema_model, ema = copy.deepcopy(diff), training.EMA(t.ema_decay)
    probes = probe_sets(data, cfg.diffusion.n_timesteps)
    opt = torch.optim.AdamW(diff.parameters(), lr=t.lr, weight_decay=t.weight_decay)
    sched = torch.optim.lr_scheduler.LambdaLR(opt, functools.partial(
        lr_factor, warmup_steps=t.warmup_steps, max_steps=t.max_steps, schedule=t.lr_schedule,
        min_ratio=t.min_lr_ratio))
    loader = data.train_dataloader()  # RandomBatchSampler(seed): our run's batches
    curve, losses, seconds, step = [], [], 0.0, 0
    out = Path(args.get("out", OUT)) / "reference.json"
    start = time.perf_counter()
    while step < steps:
        for batch in loader:
            x = batch["x"]
            loss, _ = diff.loss(x, ref_cond(x, a))  # its own t, noise, conditioning, WeightedL2
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if t.grad_clip:
                torch.nn.utils.clip_grad_norm_(diff.parameters(), t.grad_clip)
            opt.step()
            sched.step()
            step += 1
            losses.append(float(loss.detach()))
            # ours (Lightning's EMA as vdiff configures it): the live weights until ema_start,
            # then one update every ema_every steps; the reference's EMA class does the update
            if step < t.ema_start:
                ema_model.load_state_dict(diff.state_dict())
            elif step % t.ema_every == 0:
                ema.update_model_average(ema_model, diff)
            if step % every == 0 or step == steps:
                seconds += time.perf_counter() - start
                start = time.perf_counter()
                pr = {k: ref_probe(ema_model, p, a) for k, p in probes.items()}
                summary = None
                if step % eval_every == 0 or step == steps:
                    rng = torch.get_rng_state()  # the planner draws from the global RNG
                    summary = evaluate_reference(ema_model, data, cfg, episodes, eval_seed)
                    torch.set_rng_state(rng)
                curve.append(point(step, float(np.mean(losses)), pr, summary, seconds,
                                   time.perf_counter() - start))
                losses.clear()
                print(json.dumps(curve[-1]), flush=True)
                write(out, {"implementation": "jannerm/diffuser@13b4d404 (maze2d) GaussianDiffusion"
                                              " + TemporalUnet, vdiff's optimizer/schedule/EMA steps",
                            "vdiff_commit": commit(), "config": vars_of(cfg),
                            "args": args, "curve": curve})
                keep = Path(args.get("scratch", "/work/scratch/runs/ref39"))
                keep.mkdir(parents=True, exist_ok=True)
                torch.save(ema_model.state_dict(), keep / f"ref_ema_{step}.pt")
                start = time.perf_counter()
            if step >= steps:
                break


def vars_of(cfg) -> dict:
    from vdiff.config import config_to_dict

    d = config_to_dict(cfg)
    return {k: d[k] for k in ("maze", "diffusion", "model", "train", "data")}


def mode_ours(args) -> None:
    """vdiff's Diffuser column (``vdiff train``'s code) with a recording callback; stops at
    ``steps`` without changing the column's schedule (train.max_steps stays 6,000)."""
    import dataclasses

    import lightning as L

    from vdiff.training.train import train

    steps, every = int(args.get("steps", 2000)), int(args.get("every", 500))
    eval_every = int(args.get("eval_every", every))
    if steps % every or eval_every % every:
        raise ValueError("steps and eval_every must be multiples of every")
    run_dir = args.get("run_dir", "/work/scratch/runs/ref39")
    cfg = run_config([f"train.val_every={every}", f"train.ckpt_every={every}",
                      f"run_dir={run_dir}", f"eval.episodes={int(args.get('episodes', 20))}",
                      f"eval.seed={int(args.get('eval_seed', 1))}"])
    torch.set_num_threads(1)
    probes: dict = {}
    curve: list = []
    out = Path(args.get("out", OUT)) / "ours.json"

    class Record(L.Callback):
        """Runs after PlanningEvalCallback and the EMA callback: probes the weights that
        PlanningEvalCallback evaluates, reads its evaluation, and stops at ``steps``."""

        def __init__(self):
            self.losses: list[float] = []
            self.eval_start = 0.0

        def on_train_start(self, trainer, pl_module):
            probes.update(probe_sets(trainer.datamodule, cfg.diffusion.n_timesteps))

        def on_train_batch_end(self, trainer, pl_module, outputs, batch, batch_idx):
            self.losses.append(float(outputs["loss"]) if isinstance(outputs, dict) else float(outputs))

        def on_validation_epoch_start(self, trainer, pl_module):
            self.eval_start = time.perf_counter()
            self.eval_cb = next(c for c in trainer.callbacks
                                if type(c).__name__ == "PlanningEvalCallback")
            self.evaluating = trainer.global_step % eval_every == 0 or trainer.global_step >= steps
            self.eval_cb.cfg = dataclasses.replace(self.eval_cb.cfg, enabled=self.evaluating)
            # the EMA callback (before this one) has swapped the EMA weights in by now; at
            # epoch end it has swapped them out again
            self.probed = {k: ours_probe(pl_module, p) for k, p in probes.items()}

        def on_validation_epoch_end(self, trainer, pl_module):
            wall = time.perf_counter() - self.eval_start  # probes + validation + evaluation
            summary = self.eval_cb.last if self.evaluating else None
            # Lightning's Timer counts validation inside train time: take the evaluations out
            spent = sum(c["eval_seconds"] for c in curve)
            timer = next(c for c in trainer.callbacks if type(c).__name__ == "Timer")
            seconds = float(timer.time_elapsed("train")) - spent - wall
            # the loss Lightning returns is divided by accumulate_grad_batches: undo it
            scale = cfg.train.accumulate_grad_batches
            mean_loss = float(np.mean(self.losses)) * scale if self.losses else math.nan
            self.losses.clear()
            curve.append(point(trainer.global_step, mean_loss, self.probed, summary, seconds, wall))
            print(json.dumps(curve[-1]), flush=True)
            write(out, {"implementation": "vdiff DiffuserSystem (Diffuser column, x0)",
                        "vdiff_commit": commit(), "config": vars_of(cfg), "args": args,
                        "curve": curve})
            if trainer.global_step >= steps:
                trainer.should_stop = True

    train(cfg, extra_callbacks=[Record()])


def mode_plot(args) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out = Path(args.get("out", OUT))
    runs = {"reference (jannerm/diffuser)": json.loads((out / "reference.json").read_text()),
            "ours (vdiff Diffuser)": json.loads((out / "ours.json").read_text())}
    fig, axes = plt.subplots(1, 3, figsize=(14, 4))
    for label, run in runs.items():
        c = run["curve"]
        s = [p["step"] for p in c]
        axes[0].plot(s, [p["train_loss"] for p in c], "o-", label=label)
        axes[1].plot(s, [p["val_loss"] for p in c], "o-", label=label)
        e = [p for p in c if p["score"] is not None]
        axes[2].errorbar([p["step"] for p in e], [p["score"] for p in e],
                         yerr=[p["score_se"] for p in e], fmt="o-", capsize=3, label=label)
    for ax, title in zip(axes, ("training loss (interval mean)", "validation x0 MSE (fixed t, noise)",
                                "open-loop normalized score (20 ep., seed 1)"), strict=True):
        ax.set_xlabel("optimizer step")
        ax.set_title(title)
        ax.grid(alpha=0.3)
    axes[0].set_yscale("log")
    axes[1].set_yscale("log")
    axes[0].legend()
    fig.suptitle("Medium, H = 256, T = 256, x0, dim_mults (1, 2, 4), batch 32, cpu budget schedule; one seed each")
    fig.tight_layout()
    fig.savefig(out / "curves.png", dpi=120)
    print(out / "curves.png")
    # the README's table, printed from the JSON so that it is not typed by hand
    print("| step | implementation | train loss | val loss | train-window probe | score ± SE "
          "| success | train s |")
    print("|---|---|---|---|---|---|---|---|")
    steps = sorted({p["step"] for run in runs.values() for p in run["curve"]})
    for step in steps:
        for label, run in runs.items():
            for p in run["curve"]:
                if p["step"] == step:
                    score = "—" if p["score"] is None else f"{p['score']:.3f} ± {p['score_se']:.3f}"
                    success = "—" if p["success"] is None else f"{p['success']:.2f}"
                    print(f"| {step} | {label.split(' ')[0]} | {p['train_loss']:.4f} | {p['val_loss']:.4f} "
                          f"| {p['train_probe_loss']:.4f} | {score} | {success} | {p['train_seconds']:.0f} |")


if __name__ == "__main__":
    a = parse(sys.argv[1:])
    {"check": mode_check, "ref": mode_ref, "ours": mode_ours, "plot": mode_plot}[a.get("mode", "check")](a)
