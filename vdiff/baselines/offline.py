"""CQL and IQL through d3rlpy 2.8.0: dataset conversion, training with checkpoints, and a
``Policy`` over the learned actor.

We use d3rlpy's algorithms (``algo.update`` on its sampled mini-batches) but not its
``fit`` loop or its save formats: ``algo.save`` / ``load_learnable`` write and read
*pickle* (``.d3`` files can run code when loaded). Instead a checkpoint here is
``torch.save`` of plain state dicts (every network and optimizer d3rlpy's checkpointer
knows, learning-rate schedulers included), the resolved config and the step, loaded with
``torch.load(weights_only=True)``; the algorithm is rebuilt from the config and the
states are loaded into it. Training is resumable: a checkpoint every ``train.ckpt_every``
steps (atomic), the sampler reseeded from (seed, step) at every checkpoint boundary so a
resumed run repeats an uninterrupted one, and a finished run is never trained again.
"""

from __future__ import annotations

import logging
import sys
import time
from collections import defaultdict
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from vdiff.atomic import atomic_path
from vdiff.baselines.config import (
    BaselineConfig,
    CQLConfig,
    IQLConfig,
    baseline_config_to_dict,
    training_identity,
)
from vdiff.checkpoints import BASELINE_CHECKPOINT
from vdiff.config.choices import BaselineName
from vdiff.config.registry import OFFLINE_NAMES
from vdiff.config.schema import ConfigError
from vdiff.envs.maps import cell_center, get_maze
from vdiff.envs.maze2d import GOAL_RADIUS
from vdiff.envs.policies import reset_mask

log = logging.getLogger("vdiff.baselines")

OBS_DIM, ACTION_DIM = 4, 2


def import_d3rlpy():
    """d3rlpy, with its structlog messages sent to stderr at WARNING and above.

    d3rlpy configures structlog to print INFO lines to *stdout*, which would corrupt the
    JSON that ``vdiff baseline`` prints there. (Importing it also prints a notice of its
    gym dependency to stderr; d3rlpy 2.8.0 imports gym, we never use it.)"""
    import d3rlpy
    import structlog

    structlog.configure(logger_factory=structlog.PrintLoggerFactory(file=sys.stderr),
                        wrapper_class=structlog.make_filtering_bound_logger(logging.WARNING))
    return d3rlpy


# --------------------------------------------------------------------------- data


def relabelled_rewards(observations: np.ndarray, goal_xy: np.ndarray, scale: float = 1.0,
                       shift: float = 0.0) -> np.ndarray:
    """[N] float32: ``scale * 1[||xy - goal|| <= 0.5] + shift``, D4RL's single-task reward.

    Recomputed from the observations whatever the file stored, so D4RL, Minari and our
    files all train on the same task (Minari's PointMaze uses another threshold)."""
    dist = np.linalg.norm(observations[:, :2].astype(np.float64) - goal_xy, axis=-1)
    return (scale * (dist <= GOAL_RADIUS) + shift).astype(np.float32)


def build_mdp_dataset(data: Mapping[str, np.ndarray], cfg: BaselineConfig):
    """A d3rlpy ``MDPDataset`` of a loaded stream (``vdiff.data.io.load_dataset``).

    Episodes end at ``cfg.data.segmentation``'s boundaries, always as *timeouts*: Maze2D
    never terminates, so every episode end is bootstrapped through."""
    import_d3rlpy()
    from d3rlpy.dataset import MDPDataset

    from vdiff.data.windows import segment_ends

    spec = get_maze(cfg.maze)
    goal = np.asarray(cell_center(*spec.goal_cell), dtype=np.float64)
    obs = np.asarray(data["observations"], dtype=np.float32)
    ends = segment_ends(data, cfg.data.segmentation)
    ends[-1] = True  # d3rlpy drops an unfinished last episode
    return MDPDataset(
        observations=obs,
        actions=np.asarray(data["actions"], dtype=np.float32),
        rewards=relabelled_rewards(obs, goal, cfg.data.reward_scale, cfg.data.reward_shift),
        terminals=np.zeros(len(obs), dtype=np.float32),
        timeouts=ends.astype(np.float32),
    )


def dataset_path(cfg: BaselineConfig) -> Path:
    """The configured dataset, or the generated default of the maze (made if missing)."""
    if cfg.data.path:
        return Path(cfg.data.path)
    from vdiff.data.io import ensure_dataset

    return ensure_dataset(cfg.maze, steps=cfg.data.generate_steps, seed=cfg.data.seed,
                          progress=cfg.train.progress)


# --------------------------------------------------------------------------- algorithms


def _encoder(hidden: list[int]):
    import_d3rlpy()
    from d3rlpy.models.encoders import VectorEncoderFactory

    return VectorEncoderFactory(hidden_units=list(hidden))


def cql_config(cfg: CQLConfig):
    from d3rlpy import algos

    p, t = cfg.cql, cfg.train
    return algos.CQLConfig(
        actor_learning_rate=p.actor_lr, critic_learning_rate=p.critic_lr,
        temp_learning_rate=p.temp_lr, alpha_learning_rate=p.alpha_lr,
        initial_alpha=p.initial_alpha, initial_temperature=p.initial_temperature,
        alpha_threshold=p.alpha_threshold, conservative_weight=p.conservative_weight,
        n_action_samples=p.n_action_samples, actor_encoder_factory=_encoder(p.hidden),
        critic_encoder_factory=_encoder(p.hidden), n_critics=p.n_critics, tau=p.tau,
        batch_size=t.batch_size, gamma=t.gamma,
    )


def iql_config(cfg: IQLConfig):
    from d3rlpy import algos
    from d3rlpy.optimizers import AdamFactory, CosineAnnealingLRFactory

    p, t = cfg.iql, cfg.train
    # IQL decays the actor's learning rate with a cosine over the whole run (its paper and
    # d3rlpy's reproduction); T_max follows the budget's length.
    schedule = CosineAnnealingLRFactory(T_max=t.steps) if p.actor_cosine else None
    return algos.IQLConfig(
        actor_learning_rate=p.actor_lr, critic_learning_rate=p.critic_lr,
        actor_optim_factory=AdamFactory(lr_scheduler_factory=schedule),
        expectile=p.expectile, weight_temp=p.weight_temp, max_weight=p.max_weight,
        actor_encoder_factory=_encoder(p.hidden), critic_encoder_factory=_encoder(p.hidden),
        value_encoder_factory=_encoder(p.hidden), n_critics=p.n_critics, tau=p.tau,
        batch_size=t.batch_size, gamma=t.gamma,
    )


#: d3rlpy configs of the offline baselines, by name.
ALGORITHMS: dict[str, Callable[[BaselineConfig], Any]] = {
    BaselineName.cql: cql_config, BaselineName.iql: iql_config}
assert tuple(ALGORITHMS) == OFFLINE_NAMES


def build_algo(cfg: BaselineConfig):
    """The d3rlpy algorithm of ``cfg.name`` with its networks built (4-d states, 2-d actions)."""
    if cfg.name not in ALGORITHMS:
        raise ConfigError(f"name: '{cfg.name}' is not an offline baseline "
                          f"({', '.join(OFFLINE_NAMES)})")
    algo = ALGORITHMS[cfg.name](cfg).create(device=cfg.train.device)
    algo.create_impl((OBS_DIM,), ACTION_DIM)
    return algo


def _stateful_modules(algo) -> dict[str, Any]:
    """Networks and optimizer wrappers, by name (what d3rlpy's own checkpointer saves)."""
    return algo.impl.modules.create_checkpointer(algo.impl.device).modules


def module_states(algo) -> dict[str, Any]:
    return {name: module.state_dict() for name, module in _stateful_modules(algo).items()}


def load_module_states(algo, states: Mapping[str, Any], partial: bool = False) -> None:
    """Load every module's state; ``partial`` (a release, which keeps only the policy's
    networks) loads the modules ``states`` has and leaves the others as built."""
    modules = _stateful_modules(algo)
    if partial:
        unknown = sorted(set(states) - set(modules))
        if unknown:
            raise ValueError(f"release has states of unknown modules {unknown}")
        modules = {name: module for name, module in modules.items() if name in states}
    missing = sorted(set(modules) - set(states))
    if missing:
        raise ValueError(f"checkpoint lacks the states of {missing}")
    for name, module in modules.items():
        module.load_state_dict(states[name])


# --------------------------------------------------------------------------- checkpoints


def save_checkpoint(path: Path, algo, cfg: BaselineConfig, step: int, elapsed: float) -> None:
    """Write the checkpoint atomically (``vdiff.atomic``)."""
    from vdiff.provenance import git_commit

    payload = {
        "format": BASELINE_CHECKPOINT, "algo": cfg.name, "step": int(step),
        "target_steps": int(cfg.train.steps), "elapsed_s": float(elapsed),
        "states": module_states(algo), "config": baseline_config_to_dict(cfg),
        "identity": training_identity(cfg), "commit": git_commit(),
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: str | Path, map_location: str = "cpu") -> dict[str, Any]:
    """``torch.load(weights_only=True)`` of a baseline checkpoint: data, never code."""
    from vdiff.checkpoints import load_checkpoint_dict

    ckpt = load_checkpoint_dict(path, map_location=map_location)
    if ckpt.get("format") != BASELINE_CHECKPOINT:
        raise ValueError(f"{path}: not a vdiff baseline checkpoint (format {ckpt.get('format')!r})")
    return ckpt


def _derived_seed(seed: int, *keys: int) -> int:
    """A seed that depends on (seed, keys) only: (0,) the initial weights, (1, step) the
    sampler from a checkpoint boundary on."""
    return int(np.random.SeedSequence([seed, *keys]).generate_state(1)[0])


# --------------------------------------------------------------------------- training


@dataclass
class TrainOutcome:
    step: int  # gradient steps done
    finished: bool  # step == train.steps
    trained_now: int  # steps taken by this call (0: nothing left to do)
    seconds: float  # wall time of this call's training
    checkpoint: Path


def train_offline(cfg: BaselineConfig, out: Path) -> TrainOutcome:
    """Train ``cfg.name`` into ``out/checkpoints/last.pt``, resuming what is there.

    A checkpoint whose training settings differ from ``cfg`` is refused (ConfigError
    naming the keys) rather than continued or overwritten."""
    d3rlpy = import_d3rlpy()

    ckpt_path = out / "checkpoints" / "last.pt"
    t = cfg.train
    if t.num_threads is not None:
        torch.set_num_threads(t.num_threads)
    d3rlpy.seed(_derived_seed(cfg.seed, 0))  # the initial weights
    algo = build_algo(cfg)
    step, elapsed = 0, 0.0
    if ckpt_path.exists():
        ckpt = load_checkpoint(ckpt_path, map_location=t.device)
        from vdiff.config import differences

        diff = [f"{key}: {a!r} -> {b!r}"
                for key, a, b in differences(ckpt["identity"], training_identity(cfg))]
        if diff:
            raise ConfigError(f"{out}: its checkpoint was trained with other settings "
                              f"({'; '.join(diff)}); use another run_dir or seed, or delete it")
        load_module_states(algo, ckpt["states"])
        step, elapsed = int(ckpt["step"]), float(ckpt["elapsed_s"])
        algo.set_grad_step(step)
    if step >= t.steps:
        log.info("%s: training finished (%d steps), nothing to do", out, step)
        return TrainOutcome(step, True, 0, 0.0, ckpt_path)
    log.info("%s: training %s from step %d to %d", out, cfg.name, step, t.steps)
    path = dataset_path(cfg)
    from vdiff.data.io import load_dataset

    dataset = build_mdp_dataset(load_dataset(path, maze=cfg.maze), cfg)
    from torch.utils.tensorboard import SummaryWriter

    # purge_step drops the events a killed run logged after its last checkpoint (all of
    # them when it was killed before its first).
    writer = SummaryWriter(log_dir=str(out / "tensorboard"), purge_step=step)
    start, first = time.perf_counter(), step
    sums: dict[str, list[float]] = defaultdict(list)
    bar = tqdm(total=t.steps, initial=step, desc=f"{cfg.name} {cfg.maze}", unit="step",
               disable=not t.progress, leave=False)
    try:
        while step < t.steps:
            if step % t.ckpt_every == 0 or step == first:  # resumes start at a boundary
                d3rlpy.seed(_derived_seed(cfg.seed, 1, step))
            loss = algo.update(dataset.sample_transition_batch(t.batch_size))
            step += 1
            bar.update(1)
            _check_finite(loss, step, out)
            for k, v in loss.items():
                sums[k].append(float(v))
            if step % t.log_every == 0:
                _log_scalars(writer, sums, step, start, first)
            if step % t.ckpt_every == 0 or step == t.steps:
                now = elapsed + time.perf_counter() - start
                save_checkpoint(ckpt_path, algo, cfg, step, now)
                if t.max_minutes is not None and now >= 60 * t.max_minutes and step < t.steps:
                    log.warning("%s: stopped at step %d by train.max_minutes=%g; rerun to continue",
                                out, step, t.max_minutes)
                    break
    finally:
        bar.close()
        writer.close()
    seconds = time.perf_counter() - start
    return TrainOutcome(step, step >= t.steps, step - first, seconds, ckpt_path)


def _check_finite(loss: Mapping[str, float], step: int, out: Path) -> None:
    """Stop on a non-finite loss (the last checkpoint, written before it, is kept)."""
    bad = sorted(k for k, v in loss.items() if not np.isfinite(v))
    if bad:
        raise ValueError(f"{out}: non-finite {bad[0]} at step {step}; the last checkpoint is kept")


def _log_scalars(writer, sums: dict[str, list[float]], step: int, start: float, first: int) -> None:
    for k, values in sums.items():
        writer.add_scalar(f"train/{k}", float(np.mean(values)), step)
    writer.add_scalar("time/steps_per_s", (step - first) / max(time.perf_counter() - start, 1e-9), step)
    sums.clear()


# --------------------------------------------------------------------------- policy


class OfflinePolicy:
    """The ``Policy`` protocol over a d3rlpy actor: its deterministic (mean, squashed)
    action for every episode in one batched ``predict``. Sees observations only."""

    privileged = False

    def __init__(self, algo) -> None:
        self.algo = algo

    def reset(self, obs: np.ndarray, goal: np.ndarray, mask: np.ndarray | None = None) -> None:
        # Single task: the actor was trained for the maze's fixed goal, the only one it knows.
        reset_mask(len(obs), mask)

    def act(self, obs: np.ndarray) -> np.ndarray:
        actions = self.algo.predict(np.asarray(obs, dtype=np.float32))  # [N, 2] in [-1, 1]
        return np.asarray(actions, dtype=np.float64)


def load_offline_policy(path: str | Path, device: str = "cpu") -> tuple[OfflinePolicy, dict[str, Any]]:
    """Rebuild the algorithm from a checkpoint's config and load its states -> (policy, ckpt)."""
    from vdiff.baselines.config import config_from_dict

    ckpt = load_checkpoint(path, map_location=device)
    cfg = config_from_dict(ckpt["config"])
    cfg.train.device = device
    algo = build_algo(cfg)
    load_module_states(algo, ckpt["states"], partial=bool(ckpt.get("released")))
    return OfflinePolicy(algo), ckpt
