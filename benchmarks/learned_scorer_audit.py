"""Where the `learned` scorer loses reward in closed loop: every decision audited by the
reference (`model`: the point mass's equations and the wall map).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/learned_scorer_audit.py \
        releases/cpu/umaze/vd/seed0.safetensors releases/cpu/umaze/dynamics/seed0.safetensors \
        [--episodes 100] [--seed 0] [--reference results/records/cpu/umaze/vd_mppi_model/seed0.json] \
        [key=value ...] [--json OUT]

Plays ``--episodes`` episodes with the `mppi` preset and the learned scorer (the
learned-scorer column's settings, then the ``key=value`` overrides), exactly as `vdiff eval`
does; at every decision the same candidates are also scored by the reference, which decides
nothing. A decision's regret is the reference's best value minus the reference's value of the
candidate the learned scorer made the episode follow (reward steps the reference expects to
lose by that pick). Printed: the regret per episode beside the episode's return, how it
splits between decisions where the learned rollouts saw no candidate reach the goal that the
reference sees reach (``stuck``: the learned map or contact holds them back) and the rest
(``misranked``), by the episode's step, and by the distance to the goal. ``--reference``, a
record or `vdiff eval --out` JSON of the reference planner on the same episodes, adds each
episode's return under it: where the audit's regret lands is where that gap comes from.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))
from learned_scorer_decisions import add_common_args, check_common_args  # noqa: E402

from vdiff.atomic import write_text_atomic  # noqa: E402
from vdiff.config import load_config  # noqa: E402
from vdiff.config.table import load_table  # noqa: E402
from vdiff.errors import one_line_errors  # noqa: E402
from vdiff.evaluation.runner import evaluate  # noqa: E402
from vdiff.planning.build import build_policy  # noqa: E402
from vdiff.planning.bundle import load_planner  # noqa: E402
from vdiff.planning.scorers import build_scorer  # noqa: E402

#: the table's learned-scorer column, whose planner the audit plays
COLUMN = "vd_mppi_learned"
STEP_BINS = (0, 32, 64, 128, 256, 10_000)
DISTANCE_BINS = (0.0, 0.5, 1.0, 2.0, 4.0, 100.0)


class Audited:
    """A scorer that answers with ``scorer`` and keeps, per call, the reference's scores."""

    def __init__(self, scorer, reference) -> None:
        self.scorer, self.reference = scorer, reference
        self.reads = scorer.reads
        self.calls: list[dict] = []

    def __call__(self, states, ctx):
        scores = self.scorer(states, ctx)
        self.calls.append({"learned": np.asarray(scores), "reference": self.reference(states, ctx),
                           "pos": np.asarray(ctx.obs)[:, :2].copy(),
                           "goal": np.asarray(ctx.goal).copy()})
        return scores


def column_overrides(dynamics: str, maze: str) -> list[str]:
    """The learned-scorer column's evaluation settings on ``maze`` (conf/table/paper.yaml)
    with ``dynamics``."""
    column = load_table("paper").column(COLUMN)  # names its preset, whose entry is the maze's
    return [*column.evaluate, f"eval.planner.scorer.dynamics={dynamics}"]


def audit(model: str, dynamics: str, episodes: int, seed: int, overrides: list[str]) -> dict:
    bundle = load_planner(model)
    maze = bundle.cfg.maze.name
    cfg = load_config([f"maze={maze}", "budget=cpu", *column_overrides(dynamics, maze),
                       *overrides]).eval
    policy = build_policy(bundle, cfg, seed=seed, keep_history=True)
    if cfg.planner.combine != "select":
        raise ValueError("eval.planner.combine: the audit needs `select` (one followed candidate)")
    scorer = Audited(policy.mppi.scorer, build_scorer("model", maze))
    policy.mppi.scorer = scorer
    result = evaluate(policy, maze, episodes=episodes, seed=seed)
    decisions = [(step, idx, d) for step, idx, d in policy.history if d.scores.shape[1] > 1]
    if len(decisions) != len(scorer.calls):
        raise RuntimeError(f"{len(decisions)} scored decisions, {len(scorer.calls)} scorer calls")
    rows = []
    for (step, idx, d), call in zip(decisions, scorer.calls, strict=True):
        ref = call["reference"]
        picked = ref[np.arange(len(idx)), d.chosen]
        stuck = (call["learned"].max(1) < 1) & (ref.max(1) > 0)
        dist = np.hypot(*(call["pos"] - call["goal"]).T)
        for j, ep in enumerate(idx):
            rows.append({"episode": int(ep), "step": int(step), "regret": float(ref[j].max() - picked[j]),
                         "reference_best": float(ref[j].max()), "stuck": bool(stuck[j]),
                         "distance": float(dist[j]), "pos": call["pos"][j].round(3).tolist()})
    return {"maze": maze, "returns": result.returns.tolist(), "score": result.summary,
            "planner": dataclasses.asdict(cfg.planner), "sampling_steps": cfg.sampling_steps,
            "decisions": rows}


def binned(rows: list[dict], key: str, edges) -> list[dict]:
    out = []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        sel = [r for r in rows if lo <= r[key] < hi]
        out.append({key: f"[{lo:g}, {hi:g})", "decisions": len(sel),
                    "regret": round(sum(r["regret"] for r in sel), 1),
                    "stuck_regret": round(sum(r["regret"] for r in sel if r["stuck"]), 1)})
    return out


def summarize(audited: dict, reference_returns: list[float] | None) -> dict:
    rows = audited["decisions"]
    n = len(audited["returns"])
    per_episode = []
    for ep in range(n):
        mine = [r for r in rows if r["episode"] == ep]
        per_episode.append({"episode": ep, "return": audited["returns"][ep],
                            "reference_return": None if reference_returns is None
                            else reference_returns[ep],
                            "regret": round(sum(r["regret"] for r in mine), 1),
                            "stuck_regret": round(sum(r["regret"] for r in mine if r["stuck"]), 1),
                            "decisions_with_regret": sum(r["regret"] > 0 for r in mine)})
    total = sum(r["regret"] for r in rows)
    out = {"maze": audited["maze"], "episodes": n, "score": audited["score"],
           "decisions": len(rows), "regret_total": round(total, 1),
           "regret_per_episode": round(total / n, 2),
           "stuck_share_of_regret": round(sum(r["regret"] for r in rows if r["stuck"]) / total, 3)
           if total else 0.0,
           "decisions_with_regret": sum(r["regret"] > 0 for r in rows),
           "by_step": binned(rows, "step", STEP_BINS),
           "by_distance_to_goal": binned(rows, "distance", DISTANCE_BINS),
           "worst_episodes": sorted(per_episode, key=lambda e: -e["regret"])[:10]}
    if reference_returns is not None:
        gap = np.asarray(reference_returns) - np.asarray(audited["returns"])
        regret = np.asarray([e["regret"] for e in per_episode])
        out["return_gap_to_reference"] = {
            "mean": round(float(gap.mean()), 2),
            "correlation_with_regret": round(float(np.corrcoef(gap, regret)[0, 1]), 3)
            if gap.std() > 0 and regret.std() > 0 else None,
            "episodes_losing_20_or_more": int((gap >= 20).sum()),
            "their_share_of_the_gap": round(float(gap[gap >= 20].sum() / gap.sum()), 3)
            if gap.sum() > 0 else None}
    return out


def _reference_returns(path: Path, episodes: int) -> list[float]:
    data = json.loads(path.read_text())
    returns = data.get("returns")  # records and `vdiff eval --out` files both keep them
    if returns is None:
        raise ValueError(f"--reference: {path} holds no per-episode returns")
    if len(returns) < episodes:
        raise ValueError(f"--reference: {path} has {len(returns)} episodes, fewer than {episodes}")
    return [float(r) for r in returns[:episodes]]


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks/learned_scorer_audit.py",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("model", help="a released diffusion model (or checkpoint)")
    p.add_argument("dynamics", help="the maze's learned dynamics (vdiff dynamics train)")
    p.add_argument("overrides", nargs="*", help="key=value over the column's planner")
    add_common_args(p, episodes=100)
    p.add_argument("--reference", type=Path, default=None,
                   help="the reference planner's per-episode returns on the same episodes")
    args = p.parse_intermixed_args(argv)  # key=value may follow the options

    def run() -> int:
        check_common_args(args)
        reference = None if args.reference is None else _reference_returns(args.reference,
                                                                           args.episodes)
        torch.set_num_threads(1)
        audited = audit(args.model, args.dynamics, args.episodes, args.seed, args.overrides)
        out = {"model": args.model, "dynamics": args.dynamics, "seed": args.seed,
               "overrides": args.overrides, **summarize(audited, reference)}
        print(json.dumps(out, indent=1))
        if args.json:
            write_text_atomic(args.json, json.dumps({**out, "decisions": audited["decisions"]},
                                                    indent=1) + "\n")
        return 0

    return one_line_errors(p.prog, args.verbose, run)


if __name__ == "__main__":
    sys.exit(main())
