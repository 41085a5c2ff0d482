"""``vdiff eval`` and ``vdiff plan``: a trained model evaluated, or one planning decision
drawn, with the planner its ``planner=NAME`` / ``eval.*`` words compose (on the model's own
maze and budget); and the planner's words as ``--help`` lists them, from the schema."""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Sequence
from pathlib import Path

from vdiff.atomic import atomic_path, writable_file, write_text_atomic
from vdiff.config.choices import names, privileged


def print_eval(report: dict) -> None:
    extra = f", {report['seeds']} training seeds (SE between seeds)" if "seeds" in report else ""
    if "decisions_per_second" in report:
        extra += f", {report['decisions_per_second']:.0f} decisions/s"
    if "knowledge" in report:  # "none" too: a learned scorer is told from a simulator's copy
        extra += f", knows {report['knowledge']} beyond the dataset and the goal"
    if report.get("privileged"):
        extra += " (PRIVILEGED: the scorer used the simulator)"
    print(f"{report['env_id']} ({report['task']} task, {report['episodes']} episodes, "
          f"{report['planner']}): return {report['return_mean']:.1f} +- {report['return_se']:.1f}, "
          f"normalized score {report['score_mean']:.3f} +- {report['score_se']:.3f}, "
          f"success {100 * report['success_rate']:.0f}%, wall {report['wall_seconds']:.1f} s{extra}")


def split_overrides(words: Sequence[str], command: str) -> tuple[list[str], list[str]]:
    """(paths, overrides) of ``vdiff eval / plan``'s positional words: ``key=value`` words
    that are not files are overrides, of how the model is evaluated only (``planner=NAME``,
    ``eval.*``): what the model is comes from its checkpoint."""
    from vdiff.config import ConfigError

    paths, overrides = [], []
    for word in words:
        if "=" in word and not Path(word).exists():
            key = word.split("=", 1)[0]
            if key != "planner" and not key.startswith("eval."):
                raise ConfigError(f"{key}: vdiff {command} takes planner=NAME and eval.* "
                                  "overrides only (the model's own settings are its checkpoint's)")
            field = key.split(".")[1] if key.startswith("eval.") else ""
            if field in TRAINING_TIME_EVAL:
                raise ConfigError(f"{key}: a setting of the evaluations during training; "
                                  f"{TRAINING_TIME_EVAL[field].format(command)}")
            overrides.append(word)
        else:
            paths.append(word)
    return paths, overrides


#: ``eval.*`` settings that only the evaluations during training read, and what ``vdiff
#: eval`` / ``plan`` take instead (their command options).
TRAINING_TIME_EVAL = {
    "episodes": "vdiff {} runs episodes=N",
    "final_episodes": "vdiff {} runs episodes=N",
    "seed": "vdiff {} takes seed=N",
    "enabled": "vdiff {} always evaluates",
    "figure": "vdiff {} draws with video=FILE (eval) or out=FILE (plan)",
    "also": "evaluate each preset with its own planner=NAME",
    "also_episodes": "evaluate each preset with its own planner=NAME",
}

#: The commands that evaluate a model with a planner (``planner=NAME``, ``eval.*`` words).
PLANNER_COMMANDS = ("eval", "plan")


def eval_config(overrides: Sequence[str] = (), model=None):
    """EvalConfig of the ``key=value`` overrides (``planner=NAME``, ``eval.planner.k=8``,
    ``eval.sampling_steps=32``; the default planner is conf/config.yaml's), composed and
    validated like a run's of the evaluated ``model`` (its RunConfig): on its maze, so that
    a preset's per-maze entry applies, and its budget (the evaluations it sets there: 32
    denoising steps on Medium at ``cpu``), bounded by its T (not the default maze's: 32 for
    a Medium model of T = 128); a preset's ``{dynamics}`` is its budget's and maze's
    released dynamics model, which must exist."""
    from vdiff.config import load_config
    from vdiff.planning.build import released_dynamics

    if model is None:
        return load_config(overrides).eval
    eval_cfg = load_config([f"maze={model.maze.name}", f"budget={model.budget.name}",
                            f"diffusion.n_timesteps={int(model.diffusion.n_timesteps)}",
                            *overrides]).eval
    planner = released_dynamics(eval_cfg.planner, model.budget.name, model.maze.name,
                                present=True)
    return dataclasses.replace(eval_cfg, planner=planner)


def planner_words() -> str:
    """``vdiff eval / plan --help``'s list of the planner's words, from the schema's help."""
    from vdiff.config.schema import SAMPLERS, PlannerConfig

    lines = ["planner settings (key=value words; planner=NAME picks a preset of conf/planner/):",
             *section_words(PlannerConfig, "eval.planner.")]
    lines += ["  eval.sampling_steps: denoising steps (default: the model's T)",
              f"  eval.sampler {{{','.join(SAMPLERS)}}}: default {SAMPLERS[0]}"]
    return "\n".join(lines)


def section_words(cls: type, prefix: str) -> list[str]:
    """One line per setting of a planner section and of its parts, with its choices."""
    from vdiff.config.checks import choice_fields
    from vdiff.config.roles import section_type

    kinds = choice_fields(cls)
    lines = []
    for f in dataclasses.fields(cls):
        if f.name == "name":
            continue
        if section_type(f) is not None:
            lines += section_words(section_type(f), f"{prefix}{f.name}.")
            continue
        choices = f" {{{','.join(names(kinds[f.name]))}}}" if f.name in kinds else ""
        lines.append(f"  {prefix}{f.name}{choices}: {f.metadata.get('help', '')}".rstrip(": "))
    return lines


def retired_flag(word: str) -> str | None:
    """The ``key=value`` word that replaces a planner setting given as a flag (``--scorer``:
    ``eval.planner.scorer.kind=...``), or None for a word that is no such flag."""
    from vdiff.config.planner import MOVED, PlannerConfig

    name = word[2:].split("=", 1)[0].replace("-", "_") if word.startswith("--") else ""
    if name.startswith("no_"):
        name = name[3:]
    if name == "planner":
        return "planner=NAME"
    if name in ("sampling_steps", "sampler"):
        return f"eval.{name}=VALUE"
    if name in MOVED:
        return f"eval.planner.{MOVED[name]}=VALUE"
    if name in {f.name for f in dataclasses.fields(PlannerConfig)} - {"name"}:
        return f"eval.planner.{name}=VALUE"
    return None


def cmd_eval(args: argparse.Namespace) -> int:
    from vdiff.evaluation.report import evaluate_checkpoint, one_model, pool_seeds
    from vdiff.planning.bundle import load_planner

    for flag, value in (("out", args.out), ("video", args.video)):
        if value:
            writable_file(value, flag)
    if args.num_envs is not None and args.num_envs < 1:
        raise ValueError(f"num_envs: must be >= 1, got {args.num_envs} (omit it for all)")

    paths, overrides = split_overrides(args.words, "eval")
    if not paths:
        raise ValueError("vdiff eval: no checkpoint given")
    # several checkpoints are pooled as training seeds: refused before evaluating any
    # unless they are seeds of one model (not a U-Maze and a Medium model, say)
    bundles = [(path, load_planner(path)) for path in paths]
    one_model(bundles)
    # overrides are checked against the model read (its T bounds the sampling steps), a bad
    # one in one line before any episode
    eval_cfg = eval_config(overrides, bundles[0][1].cfg)
    reports = [evaluate_checkpoint(path, episodes=args.episodes, seed=args.seed, task=args.task,
                                   progress=not args.json, eval_cfg=eval_cfg,
                                   keep_paths=bool(args.video) and i == 0,
                                   num_envs=args.num_envs, bundle=bundle)
               for i, (path, bundle) in enumerate(bundles)]
    data = pool_seeds(reports)
    report = reports[0]
    if args.video:
        from vdiff.planning.video import render_episodes

        a = report.meta["action_dim"]
        path, backend = render_episodes(
            report.meta["maze"], report.paths, report.goals, args.video,
            episodes=args.video_episodes, backend=args.video_backend,
            plans=None if report.plans is None else report.plans[..., a : a + 2],
            plan_steps=report.plan_steps)
        data["video"] = {"path": str(path), "backend": backend, "episodes": args.video_episodes}
    if args.out:
        write_text_atomic(args.out, json.dumps(data, indent=2))
    if args.json:
        print(json.dumps({k: v for k, v in data.items() if k != "config"}))
    else:
        print_eval(data)
    return 0


def _parse_point(text: str, sizes: tuple[int, ...], name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(","))
    except ValueError:
        values = ()
    if len(values) not in sizes:
        raise ValueError(f"{name}: expected {' or '.join(map(str, sizes))} comma-separated "
                         f"numbers, got {text!r}")
    return values


def cmd_plan(args: argparse.Namespace) -> int:
    from vdiff.planning.build import plan_decision
    from vdiff.planning.bundle import load_planner
    from vdiff.planning.mppi_plot import plot_decision

    start = _parse_point(args.start, (2, 4), "start")
    goal = _parse_point(args.goal, (2,), "goal")
    extra, overrides = split_overrides(args.overrides, "plan")
    if extra:
        raise ValueError(f"vdiff plan: {extra[0]}: one checkpoint only, then key=value overrides")
    writable_file(args.out, "out")
    bundle = load_planner(args.checkpoint)
    eval_cfg = eval_config(overrides, bundle.cfg)
    import numpy as np

    from vdiff.envs.maps import get_maze, is_free

    spec = get_maze(bundle.cfg.maze.name)
    for name, point in (("start", start), ("goal", goal)):
        if not bool(is_free(spec, np.asarray(point[:2], dtype=float))):
            raise ValueError(f"{name} {','.join(f'{v:g}' for v in point[:2])}: not a free "
                             f"position of {spec.env_id} (outside the maze or inside a wall)")
    decision, knowledge = plan_decision(bundle, start, goal, eval_cfg, seed=args.seed)
    is_privileged = privileged(knowledge)
    a = bundle.action_dim
    p = eval_cfg.planner
    title = (f"{p.name}: k={p.k}, scorer {p.scorer.kind}{' (privileged)' if is_privileged else ''}, "
             f"{p.combine}, temperature {p.temperature:g}")
    fig = plot_decision(bundle.cfg.maze.name, decision.candidates[0, ..., a:], decision.plans[0, :, a:],
                        decision.weights[0], goal, scores=decision.scores[0], title=title)
    with atomic_path(args.out) as tmp:  # the format from the name asked for, not the temporary one
        fig.savefig(tmp, dpi=150, format=Path(args.out).suffix.lstrip(".") or "png")
    print(json.dumps({"out": args.out, "k": p.k, "scores": decision.scores[0].tolist(),
                      "weights": [round(w, 4) for w in decision.weights[0].tolist()],
                      "chosen": int(decision.chosen[0]), "knowledge": knowledge,
                      "privileged": is_privileged}))
    return 0
