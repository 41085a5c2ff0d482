"""Where the time goes: the vdiff planner's steps to the goal against the oracle's, per episode.

    .venv/bin/python benchmarks/time_to_arrival.py mazes=umaze episodes=100 split_episodes=20
    .venv/bin/python benchmarks/time_to_arrival.py mazes=medium,large episodes=50 split_episodes=20

Words (``key=value``): ``mazes=`` (comma-separated, of umaze, medium, large; needed),
``eval_seed=`` (default 1: episodes the table does not score), ``episodes=`` (default 100),
``split_episodes=`` (default 0: no split), ``records_dir=`` (default results/records).

The planner's returns: DIR/cpu/<maze>/vdiff/seed{0,1,2}.json when all three are there with
that evaluation seed and the table's vdiff cell's config at it (``reproduce.cells``'
``resolve_cell`` with ``eval.seed=S``: the same config hash; 3 training seeds, their
episodes), else a re-run of the released seed-0 model under ``planner=vdiff`` as the
preset is now (``episodes`` episodes at that evaluation seed, one thread; one training seed;
paths and plans kept; cached in runs/time_to_arrival/ by the eval config's digest). The
JSON's ``source`` says which, with the planner settings and the commit. It rebuilds the
episodes' starts and goals (`runner.episode_seeds` and the env's reset, as `evaluate` does),
rolls the oracle (`envs.oracle`: the best of its 24-member controller family per episode,
as `oracle_returns`) out from the same starts (cached), and writes
results/time_to_arrival/<maze>.json (per episode: start, goal, start distance in maze cells
(BFS on the grid) and in metres (the Chebyshev geodesic of `oracle.geodesic_map`), the
planner's return and arrival step per training seed, the oracle's arrival step and return)
and <maze>.png (also into a TensorBoard event file under runs/time_to_arrival/tensorboard/),
and prints the tables by distance bin. The expert's column (results/reference_scores.json's
fresh waypoint expert) appears only where that file has the evaluation seed.

A record holds returns only. The return counts the steps within 0.5 of the goal, so an
episode that arrives at step t (the t-th action puts it in the disk) and stays returns
T - t + 1; the planner's arrival is read as t = T + 1 - return (no arrival at return 0).
``split_episodes=M`` splits the time on the first M episodes of the re-run (made for them
alone when the table reads records), from its paths and plans, and writes per episode,
beside the true arrival and whether the agent left the disk after arriving:

- plan: the first plan's arrival row (its own length; at least 1, as a start inside the disk
  arrives at step 1) minus the oracle's arrival step;
- tracking: the steps the agent falls behind the plan it follows. At each replan (and at
  arrival) the agent's remaining geodesic distance is matched to the first row of the plan
  in force with no more left; the plan's projected arrival from there (decision step +
  rows still to the goal) moves by the lag accrued since the last decision;
- replans: how much each new plan moves that projection (a kept previous plan: 0).

plan + tracking + replans = agent arrival - oracle arrival, exactly (the terms telescope).
A plan that does not reach the disk within its horizon is extended by its last row's
geodesic distance at full speed (0.05 m a step), a lower bound on its arrival.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")  # the shared 2-core machine: one thread

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from vdiff import markdown  # noqa: E402
from vdiff.atomic import write_text_atomic  # noqa: E402
from vdiff.envs.batch import EnvBatch  # noqa: E402
from vdiff.envs.maps import bfs_distances, get_maze, xy_to_cell  # noqa: E402
from vdiff.envs.maze2d import GOAL_RADIUS, MAX_VELOCITY, Maze2DEnv  # noqa: E402
from vdiff.envs.oracle import DT, MAX_STEP, SETTLED, OraclePolicy, default_param_grid, geodesic_map  # noqa: E402
from vdiff.evaluation.runner import episode_seeds  # noqa: E402

OUT = ROOT / "results" / "time_to_arrival"
CACHE = ROOT / "runs" / "time_to_arrival"
SEEDS = (0, 1, 2)  # the table's training seeds
MAZES = ("umaze", "medium", "large")
BIN_WIDTH = {"umaze": 1, "medium": 2, "large": 3}  # cells per distance bin
FULL_SPEED = MAX_VELOCITY * DT  # metres a step at the velocity clip (Chebyshev)


# -- episodes and distances ------------------------------------------------------------------
def episodes_of(maze: str, episodes: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(starts [E, 4], goals [E, 2]) of `evaluate`'s episodes (they depend on (seed, k) only)."""
    batch = EnvBatch(maze, n=1)
    starts, goals = np.zeros((episodes, 4)), np.zeros((episodes, 2))
    for k, s in enumerate(episode_seeds(seed, episodes)):
        obs, goal = batch.reset([s])
        starts[k], goals[k] = obs[0, :4], goal[0]
    return starts, goals


class Geodesic:
    """Chebyshev geodesic distance (m) to the goal disk at any point. A point in a wall or off
    the grid (plans cut corners) reads its nearest free grid point's distance."""

    def __init__(self, maze: str, goal: np.ndarray) -> None:
        from scipy.ndimage import distance_transform_edt

        self.map = geodesic_map(get_maze(maze), np.asarray(goal, float))
        self.goal = np.asarray(goal, float)
        _, (ix, iy) = distance_transform_edt(~np.isfinite(self.map.dist), return_indices=True)
        self.filled = self.map.dist[ix, iy]  # every grid point: its nearest free point's

    def __call__(self, xy: np.ndarray) -> np.ndarray:
        xy = np.asarray(xy, float)
        idx = np.rint((xy - self.map.origin) / self.map.res).astype(np.int64)
        nx, ny = self.filled.shape
        d = self.filled[np.clip(idx[..., 0], 0, nx - 1), np.clip(idx[..., 1], 0, ny - 1)]
        # inside the disk is 0 by the reward's own test, not the grid's snapping
        return np.where(np.hypot(*np.moveaxis(xy - self.goal, -1, 0)) <= GOAL_RADIUS, 0.0, d)


def cell_distance(maze: str, starts: np.ndarray) -> np.ndarray:
    """[E] shortest path length in maze cells (BFS on the grid) from each start to the goal cell."""
    spec = get_maze(maze)
    bfs = bfs_distances(spec, spec.goal_cell)
    cells = xy_to_cell(starts[:, :2])
    return bfs[cells[:, 0], cells[:, 1]]


# -- the oracle --------------------------------------------------------------------------
def oracle_rollout(env: Maze2DEnv, policy: OraclePolicy, start: np.ndarray, goal: np.ndarray,
                   steps: int) -> tuple[float, int, bool]:
    """(return, arrival step, left the disk after arriving) of one controller from `start`;
    `oracle.rollout_return` with the first entry kept (settled: the servo holds it there)."""
    obs, _ = env.reset(options={"start": start, "goal": goal})
    policy.reset(obs[None], goal[None])
    last = len(policy.paths[0]) - 1
    total, arrive, left = 0.0, steps + 1, False
    for t in range(steps):
        obs = env.sim_step(policy.action(0, obs[0], obs[1], obs[2], obs[3]))
        dist = math.hypot(obs[0] - goal[0], obs[1] - goal[1])
        inside = dist <= GOAL_RADIUS
        if inside and arrive > steps:
            arrive = t + 1
        left |= arrive <= steps and not inside
        total += float(inside)
        if policy.aim[0] == last and dist < SETTLED and max(abs(obs[2]), abs(obs[3])) < SETTLED:
            return total + (steps - t - 1), arrive, left
    return total, arrive, left


def oracle_arrivals(maze: str, starts: np.ndarray, goals: np.ndarray,
                    eval_seed: int) -> dict[str, np.ndarray]:
    """Per episode the best-returning member of the oracle's family (`oracle_returns`' pick):
    its return, arrival step and whether it left the disk after arriving (cached)."""
    cache = CACHE / f"{maze}_oracle_seed{eval_seed}_{len(starts)}.npz"
    if cache.exists():
        data = dict(np.load(cache))
        if np.array_equal(data["starts"], starts):
            return {k: data[k] for k in ("return", "arrival", "left")}
    spec = get_maze(maze)
    env = Maze2DEnv(spec.name)
    policies = [OraclePolicy(spec, p) for p in default_param_grid()]
    out = {"return": [], "arrival": [], "left": []}
    for s, g in zip(starts, goals, strict=True):
        runs = [oracle_rollout(env, pol, s, g, spec.max_episode_steps) for pol in policies]
        best = runs[int(np.argmax([r[0] for r in runs]))]
        for key, value in zip(out, best, strict=True):
            out[key].append(value)
    out = {k: np.asarray(v) for k, v in out.items()}
    cache.parent.mkdir(parents=True, exist_ok=True)
    np.savez(cache, starts=starts, **out)
    return out


# -- the planner's returns: the table's records, or a re-run ---------------------------------
def table_records(maze: str, eval_seed: int, records_dir: Path) -> tuple[dict | None, str]:
    """({training seed: record}, why) of DIR/cpu/<maze>/vdiff/seed{0,1,2}.json when each is the
    table's vdiff cell at `eval_seed` (the config hash `resolve_cell` gives with
    ``eval.seed=S``), else (None, the first reason it is not)."""
    from vdiff.reproduce.cells import BY_KEY, Options, resolve_cell
    from vdiff.reproduce.records import cached_record

    opts = Options(records_dir=str(records_dir), overrides=(f"eval.seed={eval_seed}",),
                   progress=False)
    found = {}
    for seed in SEEDS:
        cell = resolve_cell(BY_KEY["vdiff"], maze, seed, opts)
        shown = rel(cell.cache)
        if not cell.cache.is_file():
            return None, f"{shown} is not there"
        record = cached_record(cell)
        if record is None:
            got = json.loads(cell.cache.read_text())
            return None, (f"{shown} is not the table's vdiff cell at evaluation seed {eval_seed} "
                          f"(its evaluation seed {got.get('eval_seed')}, config hash "
                          f"{str(got.get('config_hash'))[:12]}, the cell's {cell.config_hash[:12]})")
        found[seed] = dict(record, source=shown)
    return found, "the table's vdiff records"


def rel(path: Path) -> str:
    path = Path(path).resolve()
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def expert_returns(maze: str, episodes: int, eval_seed: int) -> np.ndarray | None:
    """The fresh waypoint expert's returns on the same episodes (results/reference_scores.json,
    where it has `eval_seed`), for a further column: the speed the dataset shows."""
    for entry in json.loads((ROOT / "results/reference_scores.json").read_text()):
        if entry["maze"] == maze and entry["seed"] == eval_seed and entry["episodes"] >= episodes:
            return np.asarray(entry["policies"]["expert_fresh"]["returns"][:episodes], float)
    return None


def arrival_from_return(returns: np.ndarray, steps: int) -> np.ndarray:
    """Arrival step T + 1 - return of an episode that stays (T + 1: never arrived)."""
    return np.where(returns > 0, steps + 1 - returns, steps + 1)


def release_of(maze: str) -> Path:
    return ROOT / f"releases/cpu/{maze}/arrive/seed0.safetensors"


def rerun_config(maze: str, eval_seed: int):
    """(bundle, eval config) of the re-run: the released seed-0 model under ``planner=vdiff``
    as the preset is now, at `eval_seed` (the table's vdiff cell's evaluation)."""
    from vdiff.planning.bundle import load_planner

    try:
        from vdiff.cli.planner import eval_config
    except ImportError:  # before vdiff.cli was a package
        from vdiff.cli import _eval_config as eval_config
    bundle = load_planner(release_of(maze))
    return bundle, eval_config(["planner=vdiff", f"eval.seed={eval_seed}"], bundle.cfg)


def plain(value):
    """JSON-ready: dataclasses as dicts, paths and other objects as strings."""
    return json.loads(json.dumps(dataclasses.asdict(value) if dataclasses.is_dataclass(value)
                                 else value, default=str))


def rerun(maze: str, episodes: int, eval_seed: int) -> dict:
    """The released seed-0 vdiff planner on the first `episodes` episodes of `eval_seed`,
    paths and plans kept (cached by the eval config's and the model's digest: a re-run is
    minutes of the shared CPU)."""
    import torch

    from vdiff.evaluation.report import evaluate_planner
    from vdiff.provenance import git_commit
    from vdiff.release import sha256

    torch.set_num_threads(1)
    bundle, cfg = rerun_config(maze, eval_seed)
    planner = plain(cfg.planner)
    model_sha = sha256(release_of(maze))
    key = hashlib.sha256(json.dumps([plain(cfg), model_sha], sort_keys=True).encode()).hexdigest()
    cache = CACHE / f"{maze}_seed0_eval{eval_seed}_{episodes}_{key[:12]}.npz"
    if not cache.exists():
        commit = git_commit()  # the code the re-run starts with
        start = time.time()
        r = evaluate_planner(bundle, episodes=episodes, seed=eval_seed, eval_cfg=cfg,
                             keep_paths=True, progress=False)
        meta = {"commit": commit, "wall_seconds": round(time.time() - start, 1),
                "model": rel(release_of(maze)), "model_sha256": model_sha,
                "planner": planner, "sampling_steps": cfg.sampling_steps, "sampler": cfg.sampler,
                "eval_seed": eval_seed, "episodes": episodes, "eval_config_digest": key,
                "plan_stats": r.meta.get("plan_stats"), "threads": torch.get_num_threads()}
        cache.parent.mkdir(parents=True, exist_ok=True)
        np.savez_compressed(cache, returns=np.asarray(r.returns), paths=np.asarray(r.paths, np.float32),
                            plans=np.asarray(r.plans, np.float32), plan_steps=np.asarray(r.plan_steps),
                            goals=np.asarray(r.goals), action_dim=r.meta["action_dim"],
                            meta=json.dumps(meta))
    data = dict(np.load(cache))
    data["meta"] = json.loads(str(data["meta"]))
    data["meta"]["cache"] = rel(cache)
    return data


# -- the split (a re-run with plans) -------------------------------------------------------
def plan_arrival_row(xy: np.ndarray, goal: np.ndarray, geo: Geodesic) -> float:
    """First row of a plan [H, 2] within the disk; past the horizon, its last row's geodesic
    distance at full speed added (a lower bound)."""
    inside = np.hypot(*(xy - goal).T) <= GOAL_RADIUS
    if inside.any():
        return float(inside.argmax())
    return len(xy) - 1 + float(geo(xy[-1])) / FULL_SPEED


def projection(xy: np.ndarray, goal: np.ndarray, geo: Geodesic, agent_left: float) -> float:
    """Rows still to the goal on plan `xy` [H, 2] from the first row with no more geodesic
    distance left than the agent has (`agent_left`)."""
    left = geo(xy)
    at = int(np.argmax(left <= agent_left)) if (left <= agent_left).any() else len(xy) - 1
    return plan_arrival_row(xy, goal, geo) - at


def split_episodes(maze: str, data: dict, episodes: int, oracle_arrival: np.ndarray) -> list[dict]:
    """Per episode of the first `episodes` of a re-run (`rerun`'s arrays): the split."""
    spec = get_maze(maze)
    steps = spec.max_episode_steps
    a = int(data["action_dim"])
    paths, plans, goals = data["paths"].astype(float), data["plans"].astype(float), data["goals"]
    plan_steps = [int(s) for s in data["plan_steps"]]
    geo = Geodesic(maze, goals[0])
    rows = []
    for e in range(episodes):
        goal = goals[e]
        # paths row t is after t actions; the reward counts rows 1..T (row 0 is the start)
        inside = np.hypot(*(paths[e, :, :2] - goal).T) <= GOAL_RADIUS
        inside[0] = False
        arrive = int(inside.argmax()) if inside.any() else steps + 1
        ret = float(data["returns"][e])
        left = bool(inside.any() and not inside[arrive:].all())
        # the decisions made before arrival (plan rows: xy after the actions)
        made = [(p, s) for p, s in enumerate(plan_steps)
                if s < arrive and np.isfinite(plans[e, p, 0, a])]
        tracking = replans = 0.0
        kept = 0
        first_xy = plans[e, made[0][0], :, a:a + 2]
        # step 0 + the first plan's length; a start inside the disk arrives at step 1 (the
        # reward counts rows 1..T), not at its plan's row 0
        first_rows = max(plan_arrival_row(first_xy, goal, geo), 1.0)
        projected = first_rows
        for i, (p, s) in enumerate(made):
            xy = plans[e, p, :, a:a + 2]
            if i > 0:
                prev_p, prev_s = made[i - 1]
                prev = plans[e, prev_p, :, a:a + 2]
                shifted = prev[np.minimum(np.arange(len(prev)) + s - prev_s, len(prev) - 1)]
                kept += bool(np.allclose(shifted, xy, atol=1e-4))
                agent = float(geo(paths[e, s, :2]))
                before = s + projection(prev, goal, geo, agent)  # carrying on with the old plan
                tracking += before - projected
                projected = s + projection(xy, goal, geo, agent)
                replans += projected - before
        if arrive <= steps:
            tracking += arrive - projected  # the last plan's lag up to arrival
        plan_term = first_rows - oracle_arrival[e]
        # rows the motors cannot follow: a Chebyshev move above the most one step allows
        reach = int(min(plan_arrival_row(first_xy, goal, geo), len(first_xy) - 1))
        moves = np.abs(np.diff(first_xy[: reach + 1], axis=0)).max(1) if reach else np.zeros(0)
        rows.append({
            "episode": e, "return": ret, "arrival": arrive if arrive <= steps else None,
            "arrival_from_return": int(steps + 1 - ret) if ret > 0 else None,
            "left_after_arriving": left, "decisions_before_arrival": len(made),
            "kept_previous": kept, "first_plan_rows": round(plan_arrival_row(first_xy, goal, geo), 1),
            "first_plan_fast_rows": int((moves > MAX_STEP).sum()),
            "first_plan_jump_m": round(float(moves.max()), 3) if moves.size else 0.0,
            "oracle_arrival": int(oracle_arrival[e]),
            "plan": round(plan_term, 1), "tracking": round(tracking, 1), "replans": round(replans, 1),
        })
    return rows


# -- tables and figures --------------------------------------------------------------------
def se(values) -> float:
    values = np.asarray(values, float)
    return float(values.std(ddof=1) / np.sqrt(values.size)) if values.size > 1 else 0.0


def bins_of(maze: str, dist: np.ndarray) -> list[tuple[int, int]]:
    w = BIN_WIDTH[maze]
    hi = int(dist.max())
    return [(lo, min(lo + w - 1, hi)) for lo in range(0, hi + 1, w)]


def bin_label(lo: int, hi: int) -> str:
    return f"{lo}" if lo == hi else f"{lo}-{hi}"


def planner_matrix(result: dict) -> np.ndarray:
    """[E, seeds] the planner's returns."""
    return np.asarray([[e["planner_return"][str(s)] for s in result["train_seeds"]]
                       for e in result["episodes"]], float)


def table_rows(maze: str, result: dict) -> list[dict]:
    spec = get_maze(maze)
    span = spec.ref_max - spec.ref_min
    dist = np.asarray([e["cells"] for e in result["episodes"]])
    oracle = np.asarray([e["oracle_arrival"] for e in result["episodes"]], float)
    o_ret = np.asarray([e["oracle_return"] for e in result["episodes"]], float)
    planner = planner_matrix(result)
    arr = arrival_from_return(planner, spec.max_episode_steps)
    lost = (o_ret[:, None] - planner) / span  # score the planner loses to the oracle, per run
    total = lost.sum()
    out = []
    for lo, hi in bins_of(maze, dist) + [(0, int(dist.max()))]:
        m = (dist >= lo) & (dist <= hi)
        if not m.any():
            continue
        ok = planner[m] > 0
        gap = (arr[m] - oracle[m, None])[ok]
        # SE over episodes: each episode's gap is the mean over its training seeds that arrive
        per_ep = [(a - o)[k].mean() for a, o, k in zip(arr[m], oracle[m], ok, strict=True) if k.any()]
        expert = [e["expert_arrival"] for e, keep in zip(result["episodes"], m, strict=True) if keep]
        out.append({
            "cells": bin_label(lo, hi), "all": (lo, hi) == (0, int(dist.max())),
            "episodes": int(m.sum()), "never": int((~ok).sum()),
            "planner": float(arr[m][ok].mean()) if ok.any() else None,
            "oracle": float(oracle[m].mean()),
            "expert": float(np.mean(expert)) if result["expert"] and None not in expert else None,
            "gap": float(gap.mean()) if gap.size else None, "gap_se": se(per_ep),
            "lost_per_episode": float(lost[m].mean()), "lost_se": se(lost[m].mean(1)),
            "share": float(lost[m].sum() / total) if total else 0.0,
        })
    return out


def split_rows(maze: str, result: dict) -> list[dict]:
    """The split's mean terms (± SE over the arrived episodes) by start-distance bin."""
    cells = {e["episode"]: e["cells"] for e in result["episodes"]}
    rows = [r for r in result["split"]["per_episode"] if r["arrival"] is not None]
    dist = np.asarray([cells[r["episode"]] for r in rows])
    out = []
    for lo, hi in bins_of(maze, np.asarray(list(cells.values()))) + [(0, max(cells.values()))]:
        sel = [r for r, d in zip(rows, dist, strict=True) if lo <= d <= hi]
        if not sel:
            continue
        row = {"cells": bin_label(lo, hi), "all": (lo, hi) == (0, max(cells.values())),
               "arrived": len(sel)}
        for key in ("arrival", "oracle_arrival", "plan", "tracking", "replans",
                    "decisions_before_arrival", "kept_previous"):
            values = [float(r[key]) for r in sel]
            row[key], row[key + "_se"] = float(np.mean(values)), se(values)
        gap = [r["arrival"] - r["oracle_arrival"] for r in sel]
        row["gap"], row["gap_se"] = float(np.mean(gap)), se(gap)
        out.append(row)
    return out


def markdown_table(rows: list[dict], seeds: int) -> list[str]:
    expert = any(r["expert"] is not None for r in rows)
    body = [[("all" if r["all"] else r["cells"]), r["episodes"], r["never"] or "",
             "—" if r["planner"] is None else f"{r['planner']:.1f}", f"{r['oracle']:.1f}",
             *([("—" if r["expert"] is None else f"{r['expert']:.1f}")] if expert else []),
             "—" if r["gap"] is None else f"{r['gap']:+.1f} ± {r['gap_se']:.1f}",
             f"{r['lost_per_episode']:.3f} ± {r['lost_se']:.3f}", f"{100 * r['share']:.0f} %"]
            for r in rows]
    runs = "runs" if seeds > 1 else "episodes"
    return markdown.table(["start distance (cells)", "episodes", f"{runs} never arriving",
                           "planner arrival (step)", "oracle arrival (step)",
                           *(["expert arrival (step)"] if expert else []),
                           "gap to the oracle (steps)", "score lost per episode",
                           "share of the loss"], body)


def markdown_split(rows: list[dict]) -> list[str]:
    body = [[("all" if r["all"] else r["cells"]), r["arrived"], f"{r['arrival']:.1f}",
             f"{r['oracle_arrival']:.1f}", f"{r['gap']:+.1f} ± {r['gap_se']:.1f}",
             f"{r['plan']:+.1f} ± {r['plan_se']:.1f}", f"{r['tracking']:+.1f} ± {r['tracking_se']:.1f}",
             f"{r['replans']:+.1f} ± {r['replans_se']:.1f}",
             f"{r['decisions_before_arrival']:.1f}", f"{r['kept_previous']:.1f}"] for r in rows]
    return markdown.table(["start distance (cells)", "episodes arrived", "planner arrival (step)",
                           "oracle arrival (step)", "gap (steps)", "plan", "tracking", "replans",
                           "decisions before arrival", "of them kept the old plan"], body)


def figure(maze: str, result: dict):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    spec = get_maze(maze)
    eps = result["episodes"]
    seeds = result["train_seeds"]
    dist = np.asarray([e["cells"] for e in eps])
    oracle = np.asarray([e["oracle_arrival"] for e in eps], float)
    arr = arrival_from_return(planner_matrix(result), spec.max_episode_steps)
    panels = 3 if "split" in result else 2
    fig, axes = plt.subplots(1, panels, figsize=(5 * panels, 4.2))
    ax, bx = axes[0], axes[1]
    hi = spec.max_episode_steps + 1
    sc = None
    for j, s in enumerate(seeds):
        sc = ax.scatter(oracle, arr[:, j], c=dist, cmap="viridis", s=12, alpha=0.75,
                        marker="ox^"[j], vmin=0, vmax=dist.max(), label=f"planner seed {s}")
    top = max(arr.max(), oracle.max()) + 10
    ax.plot([0, top], [0, top], color="0.3", lw=1, label="oracle")
    ax.axhline(hi, color="0.6", lw=0.8, ls=":", label=f"never (T + 1 = {hi})")
    ax.set_xlabel("oracle's arrival step")
    ax.set_ylabel("vdiff planner's arrival step (T + 1 - return)")
    ax.set_xlim(0, top)
    ax.set_ylim(0, top)
    ax.legend(fontsize=7, loc="upper left")
    fig.colorbar(sc, ax=ax, label="start distance (maze cells)")
    rows = [r for r in result["table"] if not r["all"] and r["planner"] is not None]
    centre = [np.mean([int(x) for x in r["cells"].split("-")]) for r in rows]
    bx.plot(centre, [r["oracle"] for r in rows], "o-", color="0.3", label="oracle")
    bx.errorbar(centre, [r["planner"] for r in rows], yerr=[r["gap_se"] for r in rows], fmt="o-",
                color="tab:orange", capsize=2,
                label=f"vdiff planner ({len(seeds)} seed{'s' if len(seeds) > 1 else ''}, arrived)")
    for c, r in zip(centre, rows, strict=True):
        bx.annotate(f"{r['gap']:+.0f}", (c, r["planner"]), textcoords="offset points",
                    xytext=(0, 6), ha="center", fontsize=7, color="tab:orange")
    bx.set_xlabel("start distance (maze cells, BFS on the grid)")
    bx.set_ylabel("mean arrival step")
    bx.legend(fontsize=7, loc="upper left")
    if "split" in result:
        cx = axes[2]
        srows = [r for r in result["split_table"] if not r["all"]]
        x = np.arange(len(srows))
        w = 0.22
        for i, (key, colour) in enumerate((("plan", "tab:blue"), ("tracking", "tab:red"),
                                           ("replans", "tab:green"))):
            cx.bar(x + (i - 1) * w, [r[key] for r in srows], w, yerr=[r[key + "_se"] for r in srows],
                   color=colour, capsize=2, label=key)
        cx.plot(x, [r["gap"] for r in srows], "kD", ms=4, label="sum: arrival - oracle's")
        cx.axhline(0, color="0.3", lw=0.8)
        cx.set_xticks(x, [f"{r['cells']}\n(n={r['arrived']})" for r in srows], fontsize=7)
        cx.set_xlabel("start distance (maze cells)")
        cx.set_ylabel("steps (mean ± SE over episodes)")
        cx.set_title(f"split, first {result['split']['episodes']} episodes (seed-0 re-run)",
                     fontsize=8)
        cx.legend(fontsize=7)
    fig.suptitle(f"{maze}: arrival step, vdiff planner against the oracle from the same starts "
                 f"(evaluation seed {result['eval_seed']}, {result['episodes_n']} episodes; "
                 f"{result['source']['kind']})", fontsize=9)
    fig.tight_layout()
    return fig


# -- main ------------------------------------------------------------------------------------
def study(maze: str, eval_seed: int = 1, episodes: int = 100, split: int = 0,
          records_dir: Path = ROOT / "results" / "records") -> dict:
    spec = get_maze(maze)
    steps = spec.max_episode_steps
    records, why = table_records(maze, eval_seed, records_dir)
    data = None
    if records is not None:
        seeds = list(SEEDS)
        returns = {s: np.asarray(records[s]["returns"], float)[:episodes] for s in seeds}
        source = {"kind": "the table's records (3 training seeds)",
                  "records": [records[s]["source"] for s in seeds],
                  "commits": sorted({records[s].get("commit", "") for s in seeds}),
                  "planner": records[0]["config"]["eval"]["planner"],
                  "config_hash": records[0]["config_hash"]}
    else:
        seeds = [0]
        data = rerun(maze, episodes, eval_seed)
        returns = {0: np.asarray(data["returns"], float)}
        source = {"kind": "re-run of the seed-0 release (1 training seed)",
                  "why_not_records": why, **data["meta"]}
    n = len(returns[seeds[0]])
    starts, goals = episodes_of(maze, n, eval_seed)
    start = time.time()
    oracle = oracle_arrivals(maze, starts, goals, eval_seed)
    oracle_s = time.time() - start
    expert = expert_returns(maze, n, eval_seed)
    geo = Geodesic(maze, goals[0])
    cells = cell_distance(maze, starts)
    metres = geo(starts[:, :2])
    result = {
        "maze": maze, "max_episode_steps": steps, "episodes_n": n, "eval_seed": eval_seed,
        "train_seeds": seeds, "source": source, "expert": expert is not None,
        "arrival_rule": "planner: T + 1 - return (arrives at that step and stays); oracle: "
                        "its first step within 0.5 of the goal",
        "oracle_seconds": round(oracle_s, 1), "oracle_left_after_arriving": int(oracle["left"].sum()),
        "episodes": [{
            "episode": k, "start": [round(float(x), 4) for x in starts[k]],
            "goal": [round(float(x), 4) for x in goals[k]], "cells": int(cells[k]),
            "geodesic_m": round(float(metres[k]), 3),
            "planner_return": {str(s): float(returns[s][k]) for s in seeds},
            "planner_arrival": {str(s): (int(steps + 1 - returns[s][k]) if returns[s][k] > 0 else None)
                                for s in seeds},
            "oracle_arrival": int(oracle["arrival"][k]), "oracle_return": float(oracle["return"][k]),
            "expert_arrival": None if expert is None or expert[k] <= 0 else int(steps + 1 - expert[k]),
        } for k in range(n)],
    }
    result["table"] = table_rows(maze, result)
    if split:
        split = min(split, n)
        if data is None:
            data = rerun(maze, split, eval_seed)
        result["split"] = split_summary(maze, data, split, oracle["arrival"], eval_seed)
        result["split_table"] = split_rows(maze, result)
    return result


def split_summary(maze: str, data: dict, episodes: int, oracle_arrival: np.ndarray,
                  eval_seed: int) -> dict:
    rows = split_episodes(maze, data, episodes, oracle_arrival)
    arrived = [r for r in rows if r["arrival"] is not None]
    mean = {k: float(np.mean([r[k] for r in arrived])) for k in ("plan", "tracking", "replans")}
    agree = sum(r["arrival"] == r["arrival_from_return"] for r in arrived)
    return {"model": data["meta"]["model"], "planner": "vdiff", "eval_seed": eval_seed,
            "rerun": data["meta"]["cache"], "rerun_episodes": data["meta"]["episodes"],
            "episodes": episodes, "arrived": len(arrived),
            "left_after_arriving": sum(r["left_after_arriving"] for r in rows),
            "arrival_equals_T_plus_1_minus_return": agree, "mean": mean,
            "se": {k: se([r[k] for r in arrived]) for k in ("plan", "tracking", "replans")},
            "per_episode": rows}


USAGE = ("expected mazes=umaze,medium,large eval_seed=S episodes=N split_episodes=M "
         "records_dir=DIR")


def parse(words: list[str]) -> dict | str:
    """The options of the ``key=value`` words, or the error line."""
    opts = {"mazes": None, "eval_seed": 1, "episodes": 100, "split_episodes": 0,
            "records_dir": "results/records"}
    for word in words:
        key, eq, value = word.partition("=")
        if not eq or key not in opts or not value:
            return f"{word}: {USAGE}"
        if key == "mazes":
            mazes = value.split(",")
            bad = [m for m in mazes if m not in MAZES]
            if bad:
                return f"{word}: unknown maze {bad[0]!r} (of {', '.join(MAZES)})"
            opts[key] = mazes
        elif key == "records_dir":
            opts[key] = value
        else:
            try:
                opts[key] = int(value)
            except ValueError:
                return f"{word}: {key} is an integer"
            if opts[key] < (1 if key == "episodes" else 0):
                return f"{word}: {key} is at least {1 if key == 'episodes' else 0}"
    if not opts["mazes"]:
        return f"mazes= is needed ({USAGE})"
    return opts


def main(argv: list[str] | None = None) -> int:
    opts = parse(sys.argv[1:] if argv is None else argv)
    if isinstance(opts, str):
        print(f"time_to_arrival: error: {opts}", file=sys.stderr)
        return 2
    records_dir = Path(opts["records_dir"])
    records_dir = records_dir if records_dir.is_absolute() else ROOT / records_dir
    OUT.mkdir(parents=True, exist_ok=True)
    for maze in opts["mazes"]:
        result = study(maze, opts["eval_seed"], opts["episodes"], opts["split_episodes"],
                       records_dir)
        write_text_atomic(OUT / f"{maze}.json", json.dumps(result, indent=1) + "\n")
        fig = figure(maze, result)
        fig.savefig(OUT / f"{maze}.png", dpi=120)
        tensorboard(maze, fig)
        print(f"## {maze} ({result['source']['kind']}; oracle {result['oracle_seconds']} s)")
        if "why_not_records" in result["source"]:
            print(f"records not used: {result['source']['why_not_records']}")
        print("\n".join(markdown_table(result["table"], len(result["train_seeds"]))))
        if "split" in result:
            s = result["split"]
            print(f"\nsplit over {s['episodes']} episodes: left after arriving "
                  f"{s['left_after_arriving']}; arrival = T + 1 - return in "
                  f"{s['arrival_equals_T_plus_1_minus_return']} of {s['arrived']}")
            print("\n".join(markdown_split(result["split_table"])))
        sys.stdout.flush()
    return 0


def tensorboard(maze: str, fig) -> None:
    """The figure into runs/time_to_arrival/tensorboard/ (``tensorboard --logdir`` there)."""
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(CACHE / "tensorboard" / maze))
    writer.add_figure(f"time_to_arrival/{maze}", fig, global_step=0, close=True)
    writer.close()


if __name__ == "__main__":
    raise SystemExit(main())
