"""How the `learned` scorer ranks a diffusion planner's own candidates, against the `model`
scorer (the point mass's equations and the wall map: the reference).

    OMP_NUM_THREADS=1 .venv/bin/python benchmarks/learned_scorer_decisions.py \
        releases/cpu/medium/vd/seed0.safetensors releases/cpu/medium/dynamics/seed0.safetensors \
        [--episodes 40] [--seed 0] [--sigmas 1,1.5,2] [--json OUT]

The first decision of the table's `mppi` preset (the budget's sampling steps) for each of
``--episodes`` episodes (the table's starts): its K candidates are scored by the reference,
by the learned scorer with each contact of its map (``axis``, and ``smooth`` at each blur
of ``--sigmas``), each with ``tie_break`` none and closest. Printed per learned variant:
the reference value of its pick (mean over episodes), its regret (best reference value
minus that), how often its pick is a reference-best one, and how often a candidate's
rollout reaches the goal at all. Two hybrids split the learned scorer's error between its
parts: the learned dynamics with the true wall map, and the true dynamics (the point
mass's equations) with the learned map (axis contact). ``--dilations`` also scores the
smooth contact (its default blur) on the visited grid grown by discs of those radii (grid
cells): is the map's wall too close, since the expert keeps off the real walls? No episode
is played. ``--levels`` scores the smooth contact with the learned wall at other levels of
the blurred grid (``eval.planner.scorer.contact_level``; lower is wider), with how often a candidate
the reference sees reach the goal does not under the learned scorer (``false_stuck``) and
the reverse (``false_reach``); ``--level-sigmas`` scores those levels at other blurs too.
``--fill-holes`` scores the smooth contact on the map with its enclosed unvisited regions
under those areas filled (``eval.planner.scorer.fill_holes``), and ``--ensemble`` the average over
the walls at those levels (``eval.planner.scorer.contact_levels``), with each fill.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from vdiff.atomic import writable_file, write_text_atomic  # noqa: E402
from vdiff.config import load_config  # noqa: E402
from vdiff.envs.batch import EnvBatch  # noqa: E402
from vdiff.errors import one_line_errors  # noqa: E402
from vdiff.evaluation.runner import episode_seeds  # noqa: E402
from vdiff.planning.build import build_policy  # noqa: E402
from vdiff.planning.bundle import load_planner  # noqa: E402
from vdiff.planning.learned import LearnedScorer  # noqa: E402
from vdiff.planning.scorers import build_scorer  # noqa: E402


def first_decisions(model: str, episodes: int, seed: int):
    """The candidates [N, K, H, D] of the mppi preset's first decision and their context."""
    bundle = load_planner(model)
    maze = bundle.cfg.maze.name
    # the preset as the committed decisions were measured with: K 16, the budget's steps
    cfg = load_config([f"maze={maze}", "budget=cpu", "planner=mppi", "eval.planner.k=16",
                       "eval.planner.sampling_steps=null"]).eval
    policy = build_policy(bundle, cfg, seed=seed, keep_history=True)
    seen = {}
    reference = policy.mppi.scorer

    def keep(states, ctx):
        seen["states"], seen["ctx"] = states, ctx
        return reference(states, ctx)

    policy.mppi.scorer = keep
    batch = EnvBatch(maze, n=episodes)
    obs, goal = batch.reset(episode_seeds(seed, episodes))
    policy.reset(obs.copy(), goal.copy())
    return maze, seen["states"], seen["ctx"]


def picks(reference: np.ndarray, scores: np.ndarray) -> dict[str, float]:
    n = len(reference)
    value = reference[np.arange(n), scores.argmax(1)]
    return {"reference_value_of_pick": float(value.mean()),
            "regret": float((reference.max(1) - value).mean()),
            "pick_is_best": float((value == reference.max(1)).mean())}


def mistakes(result: dict, name: str, reference: np.ndarray, scores: np.ndarray) -> None:
    """How often a candidate the reference sees reach the goal does not under ``scores``
    (``false_stuck``), and the reverse (``false_reach``), into ``result``."""
    result.setdefault("false_stuck", {})[name] = float(((reference > 0) & (scores < 1)).mean())
    result.setdefault("false_reach", {})[name] = float(((reference == 0) & (scores >= 1)).mean())


def hybrid_steps(maze: str, dynamics: str):
    """Step functions (``LearnedScorer``'s) mixing the learned model's parts with the true
    ones, to tell which part loses the learned scorer's picks."""
    from vdiff.dynamics.io import load_dynamics
    from vdiff.envs.pointmass import PointMassLimits

    model = load_dynamics(dynamics).double()
    walls = build_scorer("model", maze)  # its _blocked: the particle's disk against the map
    lim = PointMassLimits()

    def true_map(state, nxt):
        pos, vel = state[:, :2].clone(), nxt[:, 2:4].clone()
        for axis in (0, 1):
            moved = pos.clone()
            moved[:, axis] = nxt[:, axis]
            hit = torch.as_tensor(walls._blocked(moved.numpy()))
            pos = torch.where(hit[:, None], pos, moved)
            vel[:, axis] = torch.where(hit, 0.0, vel[:, axis])
        return torch.cat([pos, vel], -1)

    def point_mass(state, u):
        v = state[:, 2:4].clamp(-lim.max_velocity, lim.max_velocity) * (1 - lim.decay) + lim.gain * u
        return torch.cat([state[:, :2] + lim.dt * v, v], -1)

    def zero(state):
        return torch.zeros(len(state), dtype=state.dtype)

    return {
        "learned_dynamics_true_map":
            lambda s, u: (true_map(s, model.step(s, u, use_support=False)[0]), zero(s)),
        "true_dynamics_learned_map": lambda s, u: (model.stay_in_support(s, point_mass(s, u)), zero(s)),
    }


def dilated(dynamics: str, radius: int, folder: Path) -> str:
    """A copy of the dynamics file whose visited grid is grown by a disc of ``radius``
    cells (what is learned is unchanged)."""
    import torch.nn.functional as F

    from vdiff.dynamics.io import load_dynamics, read_dynamics_meta, save_dynamics

    model = load_dynamics(dynamics)
    r = radius  # the disc's radius in grid cells
    yy, xx = torch.meshgrid(torch.arange(-r, r + 1), torch.arange(-r, r + 1), indexing="ij")
    disc = ((yy ** 2 + xx ** 2) <= r * r + 0.5).float()[None, None]
    grown = F.conv2d(F.pad(model.support.float()[None, None], (r, r, r, r)), disc) > 0
    model.support.copy_(grown[0, 0].to(model.support.dtype))
    meta = {k: v for k, v in read_dynamics_meta(dynamics).items()
            if k not in ("format", "format_version", "architecture")}
    return str(save_dynamics(folder / f"dilated{radius}.safetensors", model, meta))


def add_common_args(p: argparse.ArgumentParser, episodes: int) -> None:
    """The options every learned-scorer benchmark takes: episodes, evaluation seed, output."""
    p.add_argument("--episodes", type=int, default=episodes)
    p.add_argument("--seed", type=int, default=0, help="the evaluation seed (the table's: 0)")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("-v", "--verbose", action="store_true")


def check_common_args(args: argparse.Namespace) -> None:
    """Bad values of `add_common_args`' options, refused before any work."""
    if args.episodes < 1:
        raise ValueError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.json:
        writable_file(args.json, "--json")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="benchmarks/learned_scorer_decisions.py",
                                description=__doc__.split("\n\n")[0])
    p.add_argument("model", help="a released diffusion model (or checkpoint)")
    p.add_argument("dynamics", help="the maze's learned dynamics (vdiff dynamics train)")
    add_common_args(p, episodes=40)
    p.add_argument("--sigmas", default="1,1.5,2",
                   help="the smooth contact's blurs (grid cells), comma-separated")
    p.add_argument("--dilations", default="",
                   help="grow the visited grid by discs of these radii (cells), comma-separated")
    p.add_argument("--levels", default="",
                   help="the smooth contact (its default blur) with the learned wall at these "
                        "levels of the blurred grid (default 0.5), comma-separated")
    p.add_argument("--level-sigmas", default="",
                   help="also score every level of --levels at these blurs (grid cells), "
                        "comma-separated")
    p.add_argument("--fill-holes", default="",
                   help="fill the map's enclosed unvisited regions under these areas (square "
                        "maze units), comma-separated")
    p.add_argument("--ensemble", default="",
                   help="also score the average over the walls at these levels, comma-separated, "
                        "unfilled and with each --fill-holes")
    args = p.parse_args(argv)

    def run() -> int:
        check_common_args(args)
        torch.set_num_threads(1)
        maze, states, ctx = first_decisions(args.model, args.episodes, args.seed)
        reference = build_scorer("model", maze)(states, ctx)
        result = {"maze": maze, "model": args.model, "dynamics": args.dynamics,
                  "episodes": args.episodes, "seed": args.seed, "k": int(states.shape[1]),
                  "reference_best": float(reference.max(1).mean()),
                  "reference_mean_candidate": float(reference.mean()),
                  "reaches_goal": {"reference": float((reference > 0).mean())},
                  "all_zero_decisions": {"reference": float((reference.max(1) == 0).mean())}}
        contacts = [("axis", None)] + [("smooth", float(v)) for v in args.sigmas.split(",") if v]
        for contact, sigma in contacts:
            for tie_break in ("none", "closest"):
                kwargs = {"contact_sigma": sigma} if sigma is not None else {}
                scores = build_scorer("learned", maze, dynamics=args.dynamics, tie_break=tie_break,
                                      contact=contact, **kwargs)(states, ctx)
                name = "learned" + (f"_smooth{sigma:g}" if sigma is not None else "")
                result[name + ("_closest" if tie_break == "closest" else "")] = picks(reference, scores)
                if tie_break == "none":
                    result["reaches_goal"][name] = float((scores >= 1).mean())
                    result["all_zero_decisions"][name] = float((scores.max(1) < 1).mean())
        levels = [float(v) for v in args.levels.split(",") if v]
        sigmas = [None] + [float(v) for v in args.level_sigmas.split(",") if v]
        for sigma, level in ((s, v) for s in sigmas for v in levels):
            for tie_break in ("none", "closest"):
                kwargs = {} if sigma is None else {"contact_sigma": sigma}
                scores = build_scorer("learned", maze, dynamics=args.dynamics, tie_break=tie_break,
                                      contact="smooth", contact_level=level, **kwargs)(states, ctx)
                name = ("learned_smooth" + ("" if sigma is None else f"_sigma{sigma:g}")
                        + f"_level{level:g}")
                result[name + ("_closest" if tie_break == "closest" else "")] = picks(reference, scores)
                if tie_break == "none":
                    result["reaches_goal"][name] = float((scores >= 1).mean())
                    mistakes(result, name, reference, scores)
        fills = [float(v) for v in args.fill_holes.split(",") if v]
        ensemble = [float(v) for v in args.ensemble.split(",") if v]
        variants = [(f"learned_smooth_fill{a:g}", {"fill_holes": a}) for a in fills]
        if ensemble:
            variants += [(f"learned_smooth_levels{'_'.join(f'{v:g}' for v in ensemble)}"
                          + (f"_fill{a:g}" if a else ""), {"contact_levels": ensemble, "fill_holes": a})
                         for a in [0.0, *fills]]
        for name, kwargs in variants:
            scores = build_scorer("learned", maze, dynamics=args.dynamics, contact="smooth",
                                  **kwargs)(states, ctx)
            result[name] = picks(reference, scores)
            mistakes(result, name, reference, scores)
        with tempfile.TemporaryDirectory() as folder:
            for radius in (int(v) for v in args.dilations.split(",") if v):
                grown = dilated(args.dynamics, radius, Path(folder))
                for tie_break in ("none", "closest"):
                    scores = build_scorer("learned", maze, dynamics=grown, tie_break=tie_break,
                                          contact="smooth")(states, ctx)
                    name = f"learned_smooth_dilated{radius}" + (
                        "_closest" if tie_break == "closest" else "")
                    result[name] = picks(reference, scores)
        for name, step in hybrid_steps(maze, args.dynamics).items():
            scores = LearnedScorer(step, dtype=torch.float64)(states, ctx)
            result[name] = picks(reference, scores)
            result["reaches_goal"][name] = float((scores >= 1).mean())
        print(json.dumps(result, indent=1))
        if args.json:
            write_text_atomic(args.json, json.dumps(result, indent=1) + "\n")
        return 0

    return one_line_errors(p.prog, args.verbose, run)


if __name__ == "__main__":
    sys.exit(main())
