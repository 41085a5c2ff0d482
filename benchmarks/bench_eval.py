"""Speed of vdiff's evaluation path (issue 4, section 5): decisions per second with receding
replanning, and evaluation throughput with episodes batched against one at a time.

    OMP_NUM_THREADS=2 .venv/bin/python benchmarks/bench_eval.py [--checkpoint CKPT]
        [--decision-episodes 1] [--episodes 8] [--threads 2] [--json F] [--quick]

Everything runs through `vdiff.evaluation.report.evaluate_planner` with an `EvalConfig`
whose planner is the `mppi` preset (conf/planner/mppi.yaml: `model` scorer, `select`,
keep_previous) on U-Maze, receding replanning every 32 steps, K and warm start per row.
A decision is one environment action of one episode: decisions/s = episodes x 300 steps /
wall seconds, env stepping, tracking, scoring and sampling included.

1. Decisions per second, episodes one at a time (num_envs = 1), K = 1 and K = 16, from
   noise and warm-started (the preset's fraction of T), for
   - `vdiff`: the cpu budget's model (conf/budget/cpu.yaml: dim 32, mults 1,2,4, H 128,
     v-prediction, T 32), untrained unless --checkpoint is given (speed does not depend
     on the weights: the replanning schedule is fixed);
   - `diffuser`: the reference Diffuser architecture, timed in the same run under the same
     planner: Diffuser's U-Maze recipe (dim 32, mults 1,4,8, x0, T 64) with Diffuser's
     module layout (bench_model.reference_from) and its sampling loop
     (bench_planning.diffuser_style_sample); from noise only, as Diffuser has no warm start.
   `steps` is the mean of denoising steps per planning call (each episode's first plan
   is from noise), `planning` the share of wall time spent sampling and scoring.
   `plan Hz` is 1 / (seconds per planning call): the decision rate if the policy replanned
   every step, the unit of the anchors (DiffuserLite 122 Hz on a GPU replanning every step;
   Diffuser about 1.3 Hz). Target: >= 20 decisions/s at K = 16 on 2 CPU cores.
2. Evaluation throughput: episodes per minute for --episodes episodes all stepped and
   planned together (num_envs = N) against one at a time (num_envs = 1), the preset as is.

Defaults take ~2-3 minutes on a quiet 2-core machine (most of it the Diffuser reference
at K = 16). Writes benchmarks/results/bench_eval.json (--quick: bench_eval_quick.json, gitignored).
--quick shrinks the models (budget=smoke, T 4), the episode counts and the replans
(every 100 steps) so that it runs in seconds (tests/test_benchmarks.py); its numbers mean nothing. Run the full
benchmark on a quiet machine: the rows are timed one after the other, not interleaved.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import numpy as np
import torch
from torch import nn

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from bench_model import matmul_gflops, reference_from  # noqa: E402
from bench_planning import diffuser_style_sample  # noqa: E402

from vdiff.atomic import writable_file  # noqa: E402
from vdiff.config import config_to_dict, load_config  # noqa: E402
from vdiff.config.schema import EvalConfig, PlannerConfig  # noqa: E402
from vdiff.data.normalizers import LimitsNormalizer  # noqa: E402
from vdiff.envs.maps import free_cells, get_maze  # noqa: E402
from vdiff.errors import one_line_errors  # noqa: E402
from vdiff.evaluation.report import evaluate_planner  # noqa: E402
from vdiff.planning.bundle import PlannerBundle, load_planner  # noqa: E402

MAZE = "umaze"
REPLAN_EVERY = 32
TARGET_DPS = 20.0  # decisions/s at K = 16, receding replanning, 2 CPU cores (issue 4)
ANCHORS_HZ = {"DiffuserLite (GPU, replanning every step)": 122.0, "Diffuser": 1.3}
VDIFF = ["budget=cpu", "variant=vd"]
DIFFUSER = ["budget=cpu", "variant=diffuser", "model.dim_mults=[1,4,8]"]
QUICK = ["budget=smoke", "diffusion.n_timesteps=4"]  # appended to either in --quick


class DiffuserLoop(nn.Module):
    """Stands in for GaussianDiffusion in the Planner: every plan runs Diffuser's sampling
    loop (full chain, from noise) on the wrapped diffusion's schedule."""

    def __init__(self, diffusion):
        super().__init__()
        self.inner = diffusion
        self.n_timesteps = diffusion.n_timesteps

    def sampling_timesteps(self, steps=None, t_start=None):
        return self.inner.sampling_timesteps(steps, t_start)

    def sample(self, model, cond, shape, steps=None, sampler="ddpm", generator=None,
               x_init=None, t_start=None, **_):
        if x_init is not None or steps not in (None, self.n_timesteps) or sampler != "ddpm":
            raise ValueError("Diffuser's loop runs the full DDPM chain from noise only")
        return diffuser_style_sample(self.inner, model, cond, shape)


def maze_normalizer(maze: str) -> LimitsNormalizer:
    """Row limits [ax, ay, x, y, vx, vy] of the maze's free space (an untrained model's
    normalizer; any fitted one times the same)."""
    cells = np.array(free_cells(get_maze(maze)), dtype=np.float64)
    lo = np.r_[-1.0, -1.0, cells.min(0) - 0.5, -5.0, -5.0]
    hi = np.r_[1.0, 1.0, cells.max(0) + 0.5, 5.0, 5.0]
    return LimitsNormalizer(6).fit(np.stack([lo, hi]))


def untrained_system(overrides: list[str]) -> PlannerBundle:
    torch.manual_seed(0)
    cfg = load_config([f"maze={MAZE}", *overrides])
    system = PlannerBundle(config_to_dict(cfg), 2, 4, maze_normalizer(MAZE))
    return system.eval().requires_grad_(False)


def diffuser_reference(overrides: list[str]) -> PlannerBundle:
    """Diffuser's recipe with Diffuser's module layout and sampling loop."""
    system = untrained_system(overrides)
    system.model = reference_from(system.model).eval().requires_grad_(False)
    system.diffusion = DiffuserLoop(system.diffusion)
    return system


def describe(system: PlannerBundle) -> str:
    c = system.cfg
    params = sum(p.numel() for p in system.model.parameters())
    return (f"dim {c.model.dim}, mults {','.join(map(str, c.model.dim_mults))}, "
            f"H {c.maze.horizon}, {c.diffusion.parameterization}, T {c.diffusion.n_timesteps}, "
            f"{params / 1e6:.2f} M params")


def planner_cfg(system: PlannerBundle, preset: PlannerConfig, k: int,
                warm: float) -> EvalConfig:
    return replace(system.cfg.eval,
                   planner=replace(preset, k=k, replan=replace(preset.replan, warm_start=warm)))


def warm_up(system: PlannerBundle, batch: int) -> None:
    """One untimed forward at the sampling batch (oneDNN builds its primitives per shape)."""
    x = torch.zeros(batch, system.horizon, system.action_dim + system.obs_dim)
    with torch.inference_mode():
        system.model(x, torch.zeros(batch, dtype=torch.long))


def run(system: PlannerBundle, cfg: EvalConfig, episodes: int, num_envs: int) -> dict:
    warm_up(system, min(num_envs, episodes) * cfg.planner.k)
    report = evaluate_planner(system, episodes=episodes, seed=0, progress=False, eval_cfg=cfg,
                             num_envs=num_envs)
    stats = report.meta["plan_stats"]
    calls = max(stats["sample_calls"], 1)
    plan_s = (stats["sample_seconds"] + stats["score_seconds"]) / calls
    return {
        "episodes": episodes, "num_envs": report.meta["num_envs"],
        "wall_seconds": round(report.wall_seconds, 3),
        "decisions_per_second": report.meta["decisions_per_second"],
        "episodes_per_minute": round(episodes / report.wall_seconds * 60, 2),
        "planning_calls": stats["sample_calls"],
        "denoise_steps_per_call": round(stats["denoise_steps"] / calls, 2),
        "ms_per_call": round(plan_s * 1e3, 2),
        "sample_ms_per_call": round(stats["sample_seconds"] / calls * 1e3, 2),
        "plan_hz": round(1 / plan_s, 2) if plan_s > 0 else None,
        "planning_share": round(calls * plan_s / report.wall_seconds, 3),
        "score_mean": report.summary["score_mean"],
    }


def decisions(systems: dict, preset: PlannerConfig, episodes: int, trained: bool) -> list[dict]:
    rows = []
    plan = [("vdiff", 1, 0.0), ("vdiff", 1, preset.replan.warm_start), ("vdiff", 16, 0.0),
            ("vdiff", 16, preset.replan.warm_start), ("diffuser", 1, 0.0), ("diffuser", 16, 0.0)]
    print(f"decisions/s, receding replanning every {preset.replan.every}, {episodes} episode(s) one "
          f"at a time ({get_maze(MAZE).max_episode_steps} decisions each)")
    print(f"  {'model':9s} {'K':>3s} {'warm':>5s} {'steps':>5s} {'ms/plan':>8s} {'plan Hz':>8s} "
          f"{'decisions/s':>12s} {'planning':>9s}" + (f" {'score':>6s}" if trained else ""))
    for name, k, warm in plan:
        system = systems[name]
        row = {"model": name, "k": k, "warm_start": warm,
               **run(system, planner_cfg(system, preset, k, warm), episodes, num_envs=1)}
        if not (trained and name == "vdiff"):
            row.pop("score_mean")  # an untrained model's score means nothing
        rows.append(row)
        print(f"  {name:9s} {k:3d} {warm:5.2f} {row['denoise_steps_per_call']:5.1f} "
              f"{row['ms_per_call']:8.1f} {row['plan_hz']:8.2f} "
              f"{row['decisions_per_second']:12.1f} {row['planning_share']:8.0%}"
              + (f" {row['score_mean']:6.3f}" if "score_mean" in row else ""))
    return rows


def throughput(system: PlannerBundle, preset: PlannerConfig, episodes: int) -> dict:
    cfg = planner_cfg(system, preset, preset.k, preset.replan.warm_start)
    one = run(system, cfg, episodes, num_envs=1)
    batched = run(system, cfg, episodes, num_envs=episodes)
    print(f"evaluation throughput, {episodes} episodes, the mppi preset (K {preset.k}, warm "
          f"{preset.replan.warm_start}, receding every {preset.replan.every})")
    for label, r in (("one at a time (num_envs 1)", one),
                     (f"batched (num_envs {episodes})", batched)):
        print(f"  {label:28s} {r['episodes_per_minute']:8.1f} episodes/min "
              f"{r['decisions_per_second']:9.1f} decisions/s  {r['wall_seconds']:7.1f} s")
    speedup = round(batched["episodes_per_minute"] / one["episodes_per_minute"], 2)
    print(f"  batching speed-up: {speedup:.2f}x")
    return {"k": preset.k, "warm_start": preset.replan.warm_start, "one_at_a_time": one,
            "batched": batched, "speedup": speedup}


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--checkpoint", help="time this trained U-Maze model instead of an untrained "
                   "cpu-budget one (adds its score over the few episodes)")
    p.add_argument("--decision-episodes", type=int, default=1,
                   help="episodes per decisions/s row, one at a time")
    p.add_argument("--episodes", type=int, default=8, help="episodes of the throughput part")
    p.add_argument("--replan-every", type=int, default=REPLAN_EVERY)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--json", type=Path, help="default benchmarks/results/bench_eval[_quick].json")
    p.add_argument("--quick", action="store_true",
                   help="tiny models, 1 and 2 episodes, replanning every 100: for the test")
    p.add_argument("-v", "--verbose", action="store_true",
                   help="a mistake's traceback, not its one line")
    args = p.parse_args(argv)
    return one_line_errors(p.prog, args.verbose, lambda: bench(args))


def bench(args: argparse.Namespace) -> int:
    if args.json:
        writable_file(args.json, "--json")
    if args.quick:
        args.decision_episodes, args.episodes, args.replan_every = 1, 2, 100
    torch.set_num_threads(args.threads)
    shrink = QUICK if args.quick else []
    mppi = load_config(["planner=mppi"]).eval.planner
    preset = replace(mppi, replan=replace(mppi.replan, kind="receding", every=args.replan_every))

    if args.checkpoint:  # a missing or broken checkpoint, another maze's: one line
        vdiff = load_planner(args.checkpoint)
        if vdiff.cfg.maze.name != MAZE:
            raise ValueError(f"--checkpoint {args.checkpoint}: a {MAZE} model is needed, got "
                             f"a {vdiff.cfg.maze.name} one")
    else:
        vdiff = untrained_system(VDIFF + shrink)
    systems = {"vdiff": vdiff, "diffuser": diffuser_reference(DIFFUSER + shrink)}
    gflops = matmul_gflops(torch.device("cpu"), n=256 if args.quick else 2048)
    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, fp32 matmul "
          f"{gflops:.0f} GFLOP/s{'  (--quick: tiny models, numbers mean nothing)' * args.quick}")
    for name, system in systems.items():
        print(f"  {name:9s} {describe(system)}")
    print(f"target: >= {TARGET_DPS:.0f} decisions/s at K = 16 on 2 CPU cores; anchors in plan Hz: "
          + ", ".join(f"{k} {v:g} Hz" for k, v in ANCHORS_HZ.items()))
    print()

    start = time.perf_counter()
    rows = decisions(systems, preset, args.decision_episodes, trained=bool(args.checkpoint))
    best16 = max(r["decisions_per_second"] for r in rows if r["model"] == "vdiff" and r["k"] == 16)
    met = best16 >= TARGET_DPS
    off = [note for bad, note in ((args.threads != 2, f"{args.threads} threads"),
                                  (args.replan_every != REPLAN_EVERY,
                                   f"replanning every {args.replan_every}"),
                                  (args.quick, "--quick")) if bad]
    print(f"  target {'met' if met else 'MISSED'}: vdiff K = 16 best {best16:.1f} decisions/s "
          f"({best16 / TARGET_DPS:.2f}x the target)"
          + (f" -- not the target's setting: {', '.join(off)}" if off else ""))
    print("  (the score side of the target, warm start against replanning from noise, is the "
          "section 4 table's; --checkpoint adds a few-episode score column)")
    print()
    tput = throughput(vdiff, preset, args.episodes)

    out = {
        "bench": "bench_eval", "quick": args.quick, "maze": MAZE,
        "replan_every": preset.replan.every,
        "threads": torch.get_num_threads(), "torch": torch.__version__,
        "machine": platform.processor() or platform.machine(), "matmul_gflops": round(gflops),
        "checkpoint": args.checkpoint, "planner_preset": asdict(preset),
        "models": {name: describe(s) for name, s in systems.items()},
        "target": {"decisions_per_second_k16": TARGET_DPS, "best_k16": best16, "met": met,
                   "setting_differs": off},
        "anchors_hz": ANCHORS_HZ, "decisions": rows, "throughput": tput,
        "seconds": round(time.perf_counter() - start, 1),
    }
    path = args.json or HERE / "results" / f"bench_eval{'_quick' if args.quick else ''}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=1) + "\n")
    print(f"\nwrote {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
