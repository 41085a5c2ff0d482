"""Reference returns of Maze2D: random, D4RL's expert procedure, the honest expert, the oracle.

All policies play the same episodes (`evaluate` with one seed):

- `random`: uniform actions, D4RL's `generate_ref_min_score.py` (its ref_min);
- `expert_reused`: D4RL's `maze2d_controller.py` (its ref_max): *one* waypoint controller
  for all episodes in sequence. With the fixed goal its target never changes, so it never
  replans and heads for the goal from where the last episode left its waypoints: about
  half the episodes fail. This is the check that the port is faithful;
- `expert_fresh`: the same controller made afresh for every episode (the honest expert);
- `oracle`: the best of a family of full-speed controllers per episode (`envs.oracle`), a
  return a controller can reach, and `upper_bound`, a return none can beat.

Run: `vdiff refscores umaze medium large`.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from vdiff import markdown
from vdiff.atomic import write_text_atomic
from vdiff.envs.maps import MAZES, get_maze
from vdiff.envs.oracle import oracle_returns, return_upper_bound
from vdiff.envs.policies import ExpertPolicy, RandomPolicy

POLICIES = ("random", "expert_reused", "expert_fresh", "oracle", "upper_bound")
LABELS = {
    "random": "random",
    "expert_reused": "expert, reused controller (D4RL's procedure)",
    "expert_fresh": "expert, fresh controller",
    "oracle": "oracle",
    "upper_bound": "upper bound",
}


def measure_reference_scores(
    maze: str,
    episodes: int = 100,
    seed: int = 0,
    progress: bool = True,
    policies: tuple[str, ...] = POLICIES,
    check_episodes: int = 0,
) -> dict[str, Any]:
    """Measure the reference returns of `maze` over `episodes` episodes (JSON-ready dict).

    `policies` picks a subset of `POLICIES`; the oracle and the bound need `expert_fresh`'s
    episodes, which are then run as well. `check_episodes > 0` adds `"check"`: random and
    reused-expert returns over that many further episodes (seed + 1), a tighter estimate of
    what D4RL's 100-episode procedure gives on average (its own refs carry that noise too).
    """
    unknown = set(policies) - set(POLICIES)
    if unknown:
        raise ValueError(f"unknown policies {sorted(unknown)}; choose from {POLICIES}")
    # evaluation builds on envs; imported here so that envs never needs it at import time.
    from vdiff.evaluation.runner import evaluate

    spec = get_maze(maze)
    out: dict[str, Any] = {
        "maze": spec.name,
        "env_id": spec.env_id,
        "episodes": episodes,
        "seed": seed,
        "max_episode_steps": spec.max_episode_steps,
        "d4rl": {"ref_min": spec.ref_min, "ref_max": spec.ref_max},
        "policies": {},
    }
    runs = {
        "random": (RandomPolicy(seed), None),
        # One env: one controller plays every episode in turn, as D4RL's script.
        "expert_reused": (ExpertPolicy(spec, fresh_per_episode=False, seed=seed), 1),
        "expert_fresh": (ExpertPolicy(spec, fresh_per_episode=True, seed=seed), None),
    }
    wanted = set(policies)
    if wanted & {"oracle", "upper_bound"}:
        wanted.add("expert_fresh")
    fresh = None
    for name, (policy, num_envs) in runs.items():
        if name not in wanted:
            continue
        result = evaluate(
            policy,
            spec.name,
            episodes,
            seed,
            num_envs=num_envs,
            progress=progress,
            desc=f"{name} {spec.name}",
        )
        out["policies"][name] = _entry(result.returns, spec, result.wall_time)
        fresh = result if name == "expert_fresh" else fresh
    if "oracle" in wanted:
        start_time = time.perf_counter()
        best, _ = oracle_returns(spec, fresh.starts, fresh.goals, progress=progress)
        out["policies"]["oracle"] = _entry(best, spec, time.perf_counter() - start_time)
    if "upper_bound" in wanted:
        bound = return_upper_bound(spec, fresh.starts, np.array(spec.goal_cell, dtype=float))
        out["policies"]["upper_bound"] = _entry(bound, spec, 0.0)
    if check_episodes > 0:
        out["check"] = {"episodes": check_episodes, "seed": seed + 1}
        for name in ("random", "expert_reused"):
            policy, num_envs = (
                (RandomPolicy(seed + 1), None)
                if name == "random"
                else (ExpertPolicy(spec, fresh_per_episode=False, seed=seed + 1), 1)
            )
            result = evaluate(
                policy,
                spec.name,
                check_episodes,
                seed + 1,
                num_envs=num_envs,
                progress=progress,
                desc=f"check {name} {spec.name}",
            )
            out["check"][name] = _entry(result.returns, spec, result.wall_time)
    return out


def _entry(returns: np.ndarray, spec: Any, wall_time: float) -> dict[str, Any]:
    from vdiff.evaluation.scores import summarize

    return {
        **summarize(returns, spec),
        "wall_time_s": round(wall_time, 2),
        "returns": [float(r) for r in returns],
    }


def _pm(entry: dict[str, Any] | None, key: str, digits: int) -> str:
    if entry is None:
        return "—"
    return f"{entry[key + '_mean']:.{digits}f} ± {entry[key + '_se']:.{digits}f}"


def format_table(results: list[dict[str, Any]]) -> str:
    """Markdown tables of returns (ours beside D4RL's) and normalized scores."""
    rows = []
    for r in results:
        p, d = {k: r["policies"].get(k) for k in POLICIES}, r["d4rl"]
        reused = p["expert_reused"]
        rows.append([r["maze"], _pm(p["random"], "return", 1), d["ref_min"], _pm(reused, "return", 1),
                     d["ref_max"], f"{reused['return_mean'] / d['ref_max']:.2f}" if reused else "—",
                     _pm(p["expert_fresh"], "return", 1), _pm(p["oracle"], "return", 1),
                     f"{p['upper_bound']['return_mean']:.1f}" if p["upper_bound"] else "—"])
    returns = markdown.table(["maze", "random", "D4RL ref_min", "expert, reused (D4RL's procedure)",
                              "D4RL ref_max", "reused / ref_max", "expert, fresh", "oracle", "upper bound"], rows)
    score_rows = []
    for r in results:
        cells = []
        for k in POLICIES:
            e = r["policies"].get(k)
            cell = _pm(e, "score", 2)
            if e is not None and k != "upper_bound":
                cell += f" ({100 * e['success_rate']:.0f}% success)"
            cells.append(cell)
        score_rows.append([r["maze"], *cells])
    scores = markdown.table(["maze", *(LABELS[k] for k in POLICIES)], score_rows)
    episodes = sorted({r["episodes"] for r in results})
    table = "\n".join([f"Returns over {', '.join(map(str, episodes))} episodes, mean ± standard error:", "",
                       *returns, "", "Normalized scores (1.0 = D4RL's ref_max), mean ± standard error; success = "
                       "within 0.5 of the goal at least once:", "", *scores]) + "\n"
    return table + _check_table([r for r in results if "check" in r])


def _check_table(results: list[dict[str, Any]]) -> str:
    """D4RL's two procedures over many more episodes, beside D4RL's refs."""
    if not results:
        return ""
    rows = [[r["maze"], r["check"]["episodes"], _pm(r["check"]["random"], "return", 1), r["d4rl"]["ref_min"],
             _pm(r["check"]["expert_reused"], "return", 1), r["d4rl"]["ref_max"],
             f"{r['check']['expert_reused']['return_mean'] / r['d4rl']['ref_max']:.2f}"] for r in results]
    lines = ["\nD4RL's procedures over more episodes (seed + 1, independent of the table above):\n",
             *markdown.table(["maze", "episodes", "random", "D4RL ref_min", "expert, reused", "D4RL ref_max",
                              "reused / ref_max"], rows)]
    return "\n".join(lines) + "\n"


NOTES = """\
How to read this. D4RL's ref_max comes from its script `maze2d_controller.py`, which makes one
waypoint controller and reuses it for all episodes. The controller recomputes its waypoints
only when the target cell changes, and the goal is fixed, so after the first episode it keeps
steering at the old waypoints (mostly straight at the goal) and gets stuck on walls in about
half the episodes. Our `expert_reused` repeats that procedure (one env, one controller, the
episodes in turn) and is the check that this port is faithful. A controller made afresh per
episode (`expert_fresh`) reaches the goal every time, so any planner that reliably reaches
the goal scores well above 1.0. The oracle is the best of a family of full-speed,
corner-cutting controllers chosen per episode on the true simulator: a return a controller
can reach. The upper bound is a return none can beat (kinematic: per-axis speed and
acceleration limits along the shortest Chebyshev path, ignoring the speed a slanted contact
at a wall corner can shift between axes). The true optimum lies between the two.

D4RL's refs are themselves single 100-episode runs, so they carry the noise of our
100-episode columns (the reused expert's standard error is 8-12% of its mean: a run
succeeds or fails on where the previous episode left the controller). The last table
repeats D4RL's two procedures over many more episodes for the tighter comparison.
"""


def format_report(results: list[dict[str, Any]]) -> str:
    """The markdown page: title, the command that produced it, the tables, the notes."""
    command = results[0].get("command", "vdiff refscores")
    return (
        "# Maze2D reference returns\n\n"
        f"Produced by `{command}` (episodes per policy and maze: "
        f"{results[0]['episodes']}, seed {results[0]['seed']}; every policy plays the same "
        "episodes).\n\n" + format_table(results) + "\n" + NOTES
    )


def add_arguments(parser: argparse.ArgumentParser) -> argparse.ArgumentParser:
    """The options of `vdiff refscores`."""
    parser.add_argument("mazes", nargs="*", default=list(MAZES), help="umaze, medium, large")
    parser.add_argument("--episodes", type=int, default=100)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--json", type=Path, help="write the results as JSON here")
    parser.add_argument("--md", type=Path, help="write the markdown tables here")
    parser.add_argument("--policies", nargs="+", default=list(POLICIES), choices=POLICIES)
    parser.add_argument(
        "--check-episodes",
        type=int,
        default=0,
        help="also run random and reused expert over this many episodes",
    )
    parser.add_argument("--no-progress", action="store_true")
    parser.add_argument("--from-json", type=Path, help="re-render tables from saved results")
    return parser


def run(args: argparse.Namespace, command: str) -> None:
    """Measure (or re-render) and write; `command` is recorded in the results."""
    if args.from_json:
        results = json.loads(args.from_json.read_text())
        _write(results, args)
        return
    results = [
        measure_reference_scores(
            m,
            args.episodes,
            args.seed,
            progress=not args.no_progress,
            policies=tuple(args.policies),
            check_episodes=args.check_episodes,
        )
        for m in args.mazes
    ]
    for r in results:
        r["command"] = command
    _write(results, args)


def _write(results: list[dict[str, Any]], args: argparse.Namespace) -> None:
    """Print the tables; write the JSON (unless re-rendering) and the markdown page."""
    print(format_table(results))
    if args.json and not args.from_json:
        write_text_atomic(args.json, json.dumps(results, indent=1) + "\n")
    if args.md:
        write_text_atomic(args.md, format_report(results))

