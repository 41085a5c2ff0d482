"""Planners side by side: the same checkpoints and episodes through every row of a grid.

    vdiff compare CKPT [CKPT ...] [grid=planners] [episodes=50]
        [out=results/planners/umaze] [rows=0,3] [force=true]

A grid (``conf/compare/<name>.yaml``) lists rows, each a preset of ``conf/planner/`` with
field overrides of ``eval.planner`` and, where the row says (``eval:``), of how plans are
sampled (``sampling_steps``, ``sampler``). Every (row, checkpoint) result is a JSON file under
``--out/<grid>/`` named by the row's settings and the checkpoint's training seed, written
as soon as it is measured: a killed comparison resumes where it stopped, and several
processes (one per checkpoint, say) can fill the same folder. A folder holds the training
seeds of one model: a checkpoint of another model (another training config) is refused with
a one-line error, so give each model its own ``--out``. ``--render`` (or the end of
every run) writes ``--out/<grid>.md``: score +- standard error between training seeds,
success, decisions per second, and which rows used the true simulator.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from vdiff import markdown
from vdiff.atomic import write_text_atomic
from vdiff.checkpoints import RELEASES, load_checkpoint_dict
from vdiff.config import ConfigError, load_config
from vdiff.config.identity import digest, result_config
from vdiff.config.loading import conf_dir
from vdiff.config.schema import EvalConfig, PlannerConfig
from vdiff.evaluation.scores import summarize, summarize_runs
from vdiff.planning.build import released_dynamics


def planner_key(settings: dict[str, Any]) -> str:
    """A file-name-safe id of a compared planner's settings (a ``PlannerConfig`` as a dict):
    what its result depends on by the declared roles (``identity.result_config``; the
    preset's name is a label), hashed."""
    identity = result_config(settings, PlannerConfig)
    goals = identity.get("goals") or {}
    if goals.get("arrival_fractions") is not None:  # [1, 0.5] and [1.0, 0.5]: one key
        goals["arrival_fractions"] = [float(f) for f in goals["arrival_fractions"]]
    scorer, replan = settings.get("scorer") or {}, settings.get("replan") or {}
    return f"{scorer.get('kind', 'plan')}-{settings.get('combine', 'select')}-" \
           f"{replan.get('kind', 'none')}-{digest(identity, 10)}"


#: The ``eval.*`` settings a grid row may give beside its planner: how plans are sampled.
SAMPLING = ("sampling_steps", "sampler")


@dataclasses.dataclass(frozen=True)
class Row:
    label: str
    planner: PlannerConfig
    # eval.sampling_steps / eval.sampler of this row; empty: all T steps, DDPM
    sampling: tuple[tuple[str, Any], ...] = ()

    @property
    def key(self) -> str:
        """The settings' ``planner_key`` (the label is free text; a ``{dynamics}`` placeholder
        is part of it, as the model it names follows from the folder's one model), and the
        row's sampling settings when it gives any (rows without keep their keys)."""
        key = planner_key(dataclasses.asdict(self.planner))
        return key if not self.sampling else f"{key}-{digest(dict(self.sampling), 8)}"

    def eval_config(self, planner: PlannerConfig) -> EvalConfig:
        return EvalConfig(planner=planner, **dict(self.sampling))

    def for_model(self, budget: str, maze: str, releases: str | Path = RELEASES) -> PlannerConfig:
        """The planner evaluated on a model of ``budget`` / ``maze``: ``{dynamics}`` becomes
        that maze's released dynamics model."""
        return released_dynamics(self.planner, budget, maze, releases)


def _override(key: str, value: Any) -> list[str]:
    """``eval.planner.KEY=VALUE`` as the command line writes it, the value as JSON (which is
    YAML: null, lists, and a quoted ``{dynamics}`` that stays a string); a part's settings
    (``replan: {every: 64}``) one word each (``eval.planner.replan.every=64``)."""
    if isinstance(value, dict):
        return [word for k, v in value.items() for word in _override(f"{key}.{k}", v)]
    return [f"eval.planner.{key}={json.dumps(value)}"]


def load_grid(name: str, root: Path | None = None, maze: str | None = None) -> list[Row]:
    """The rows of ``conf/compare/<name>.yaml``, each composed like ``vdiff eval``'s config
    on a model of ``maze`` (``maze=MAZE planner=PRESET eval.planner.KEY=VALUE ...``: a
    preset's per-maze entry applies; default: the default maze) and validated; errors name
    the row. A ``{dynamics}`` setting stays a placeholder (``Row.for_model`` fills it)."""
    path = (root or conf_dir()) / "compare" / f"{name}.yaml"
    if not path.is_file():
        raise ConfigError(f"grid {name!r}: no {path}")
    rows = []
    for i, spec in enumerate(OmegaConf.to_container(OmegaConf.load(path))["rows"]):
        unknown = set(spec) - {"label", "preset", "set", "eval"}
        sampling = spec.get("eval") or {}
        unknown |= {f"eval.{k}" for k in set(sampling) - set(SAMPLING)}
        if unknown:
            raise ConfigError(f"{path.name} row {i}: unknown keys {sorted(unknown)}")
        words = [*([f"maze={maze}"] if maze else []),
                 *([f"planner={spec['preset']}"] if "preset" in spec else []),
                 *(w for k, v in (spec.get("set") or {}).items() for w in _override(k, v)),
                 # the largest T of any maze's model bounds the steps until a model is read
                 "diffusion.n_timesteps=256",
                 *(f"eval.{k}={json.dumps(v)}" for k, v in sampling.items())]
        try:
            evaluated = load_config(words).eval
        except ConfigError as err:
            raise ConfigError(f"{path.name} row {i} ({spec.get('label')}): {err}") from None
        if "sampling_steps" in sampling and evaluated.planner.sampling_steps is not None:
            raise ConfigError(  # the planner's own steps would win over the row's
                f"{path.name} row {i} ({spec.get('label')}): eval.sampling_steps="
                f"{sampling['sampling_steps']} under a planner with its own "
                f"eval.planner.sampling_steps={evaluated.planner.sampling_steps}; give the "
                "row's steps as set: {sampling_steps: N}")
        rows.append(Row(str(spec.get("label", evaluated.planner.name)), evaluated.planner,
                        tuple((k, getattr(evaluated, k)) for k in SAMPLING if k in sampling)))
    return rows


def write_result(path: Path, data: dict[str, Any]) -> None:
    """One compared planner's result, as every one is stored."""
    write_text_atomic(path, json.dumps(data, indent=1))


def _result_path(out: Path, row: Row, train_seed: int) -> Path:
    return out / f"{row.key}-seed{train_seed}.json"


def _check_one_model(out: Path, model: str, maze: str, ckpt: str | Path) -> None:
    """``out`` holds the training seeds of one model: results are keyed by training seed
    alone, so another model's seed 0 would be served (and pooled) as this one's. Results
    written before they named their model are told apart by their maze."""
    from vdiff.envs.maps import get_maze

    env_id = get_maze(maze).env_id
    for path in sorted(out.glob("*-seed*.json")):
        done = json.loads(path.read_text())
        if done.get("model") not in (None, model) or done.get("env_id", env_id) != env_id:
            raise ConfigError(
                f"{out} holds results of another model ({path.name}, from "
                f"{done.get('checkpoint')}) than {ckpt}: give each model its own out=")


def run_grid(checkpoints: Sequence[str | Path], rows: Sequence[Row], out: Path,
             episodes: int, seed: int = 0, force: bool = False, progress: bool = True) -> None:
    """Evaluate every (row, checkpoint) not yet on disk; each result is written at once.
    ``out`` is one model's folder: a checkpoint of another model is refused."""
    from vdiff.atomic import writable_dir
    from vdiff.evaluation.report import evaluate_planner, one_model
    from vdiff.planning.bundle import load_planner

    bundles = [(ckpt, load_planner(ckpt)) for ckpt in checkpoints]
    model = one_model(bundles)
    _check_one_model(out, model, bundles[0][1].cfg.maze.name, checkpoints[0])
    for (ckpt, bundle), (i, row) in itertools.product(bundles, enumerate(rows)):
        steps = dict(row.sampling).get("sampling_steps")  # before any episode
        if steps is not None and steps > bundle.cfg.diffusion.n_timesteps:
            raise ConfigError(f"eval.sampling_steps: row {i} ({row.label}) samples {steps} "
                              f"steps, {ckpt} has T = {bundle.cfg.diffusion.n_timesteps}")
    writable_dir(out, "--out")
    for ckpt, bundle in bundles:
        for i, row in enumerate(rows):
            path = _result_path(out, row, bundle.cfg.seed)
            if path.is_file() and not force:
                done = json.loads(path.read_text())
                if done.get("episodes") == episodes and done.get("eval_seed") == seed:
                    continue
            print(f"[{i + 1}/{len(rows)}] {row.label} <- {ckpt}", file=sys.stderr, flush=True)
            planner = row.for_model(bundle.cfg.budget.name, bundle.cfg.maze.name)
            report = evaluate_planner(bundle, episodes=episodes, seed=seed, progress=progress,
                                     eval_cfg=row.eval_config(planner))
            data = {k: v for k, v in report.to_json().items() if k != "config"}
            data.update(label=row.label, checkpoint=str(ckpt), model=model,
                        checkpoint_step=bundle.meta.get("global_step"))
            if row.sampling:
                data.update(sampling=dict(row.sampling))
            if planner is not row.planner:  # the settings as the row (and its key) has them
                data.update(planner_settings=dataclasses.asdict(row.planner),
                            dynamics=planner.scorer.dynamics)
            write_result(path, data)


def summarize_row(results: list[dict[str, Any]]) -> dict[str, Any]:
    """Between-seed summary of one row's per-checkpoint results."""
    maze = results[0]["maze"]
    returns = [r["returns"] for r in results]
    s = summarize_runs(returns, maze)
    dps = [r["decisions_per_second"] for r in results]
    calls = [r.get("plan_stats", {}).get("denoise_steps") for r in results]
    return {**s, "seed_scores": [summarize(r, maze)["score_mean"] for r in returns],
            "decisions_per_second": sum(dps) / len(dps),
            "denoise_steps": None if None in calls else sum(calls) / len(calls),
            "privileged": any(r.get("privileged") for r in results)}


def render(rows: Sequence[Row], out: Path, grid: str) -> str:
    """Markdown table of every row that has results in ``out``."""
    body = []
    commits, steps = set(), set()
    for row in rows:
        results = [json.loads(p.read_text()) for p in sorted(out.glob(f"{row.key}-seed*.json"))]
        if not results:
            body.append([row.label, "not run", "", "", "", "", ""])
            continue
        commits.update(r.get("commit") for r in results)
        steps.update(r.get("checkpoint_step") for r in results)
        s = summarize_row(results)
        mark = " †" if s["privileged"] else ""
        per = " / ".join(f"{v:.3f}" for v in s["seed_scores"])
        calls = "" if s["denoise_steps"] is None else f"{s['denoise_steps']:.0f}"
        body.append([f"{row.label}{mark}", f"{s['score_mean']:.3f} ± {s['score_se']:.3f}", per,
                     f"{100 * s['success_rate']:.0f}%", f"{s['decisions_per_second']:.1f}", calls,
                     f"{s['episodes']} ({s['seeds']} seeds)"])
    lines = markdown.table(["planner", "score ± SE", "per seed", "success", "decisions/s", "model calls",
                            "episodes"], body)
    lines += ["", "† uses the true simulator to score candidates (privileged information).",
              "SE is between training seeds when there are several (else over episodes).",
              "decisions/s: environment actions per second of one process (all its episodes "
              "step and plan together), on the machine as it was; model calls: batched "
              "denoiser calls per episode (every episode plans in the same calls), the "
              "machine-free cost.",
              f"Grid: conf/compare/{grid}.yaml; per-result JSON in {out}/; "
              f"commits {sorted(c for c in commits if c)}; checkpoint steps {sorted(s for s in steps if s is not None)}."]
    return "\n".join(lines) + "\n"


def _add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("checkpoint", nargs="*", help="checkpoints (one per training seed)")
    p.add_argument("--grid", default="planners", help="conf/compare/<grid>.yaml")
    p.add_argument("--episodes", type=int, default=50, help="episodes per checkpoint and row")
    p.add_argument("--seed", type=int, default=0, help="evaluation seed (same episodes for all)")
    p.add_argument("--out", default="results/planners", help="folder of results")
    p.add_argument("--rows", default=None, help="comma-separated row indices (default: all)")
    p.add_argument("--force", action="store_true", help="re-measure results already on disk")
    p.add_argument("--threads", type=int, default=None, help="torch threads (default: torch's)")
    p.add_argument("--no-progress", action="store_true")


def add_parser(sub: argparse._SubParsersAction, help: str) -> None:
    """``vdiff compare CKPT ... [grid=planners] [episodes=50] ...``."""
    p = sub.add_parser("compare", help=help, description=__doc__,
                       formatter_class=argparse.RawDescriptionHelpFormatter)
    _add_arguments(p)
    p.set_defaults(func=_run)


def grid_maze(checkpoints: Sequence[str | Path], out: Path) -> str | None:
    """The maze the grid's rows are composed for: the first checkpoint's, else that of the
    results already in ``out`` (a render alone), else None (the default maze)."""
    if checkpoints:
        return load_checkpoint_dict(checkpoints[0]).get("vdiff", {}).get("config", {}) \
            .get("maze", {}).get("name")
    done = sorted(out.glob("*-seed*.json"))
    return json.loads(done[0].read_text()).get("maze") if done else None


def _run(args: argparse.Namespace) -> int:
    if args.threads:
        import torch

        torch.set_num_threads(args.threads)
    out = Path(args.out) / args.grid
    rows = load_grid(args.grid, maze=grid_maze(args.checkpoint, out))
    chosen = rows
    if args.rows:
        try:
            chosen = [rows[int(i)] for i in args.rows.split(",")]
        except (ValueError, IndexError):
            raise ValueError(f"--rows: indices in 0..{len(rows) - 1}, got {args.rows!r}") from None
    if args.checkpoint:  # a missing or broken checkpoint, or another model's: one line
        run_grid(args.checkpoint, chosen, out, episodes=args.episodes, seed=args.seed,
                 force=args.force, progress=not args.no_progress)
    table = render(rows, out, args.grid)
    write_text_atomic(Path(args.out, f"{args.grid}.md"), table)
    print(table)
    return 0

