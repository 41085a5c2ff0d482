"""A lost storage rebuilt from the study's committed report (what the report does not show
is named in the rebuilt study: ``REBUILD_LACKS``)."""

from __future__ import annotations

import argparse
import json
import logging
import re
import subprocess
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from vdiff.atomic import writable_dir
from vdiff.sweeps.report import NOT_RECORDED
from vdiff.sweeps.storage import compact_sqlite, open_storage, shown_url, sqlite_file, storage_url

log = logging.getLogger("vdiff.sweeps")

# What a study rebuilt from its report cannot have: the report shows neither these user
# attributes nor the trials' times, and rounds what it shows.
REBUILD_LACKS = (
    "per-episode returns and return_mean, the model hashes, train and eval seconds, "
    "decisions_per_second, plan_stats, planner, privileged and denoiser_rows of every trial; "
    "start and end times (a rebuilt trial's are the rebuild's); intermediate values; the failed "
    "trial's parameters; the score SE, success rate, seconds per decision and trained/reused of "
    "a trial that is neither among the report's best trials nor its cell's best (not recorded); "
    "and full precision (values as the report rounds them: score and SE 3 decimals, eta and "
    "success 2, seconds per decision 4; a full-budget score is the middle of the interval its "
    "rounded score and 95% bar allow, stored as score_bounds)")


_SCORE = r"(-?\d+\.\d+|nan)"


_HEADER = re.compile(
    r"Maze `(?P<maze>[^`]*)`, budget `(?P<budget>[^`]*)`, overrides `(?P<overrides>[^`]*)`; "
    r"evaluation (?P<episodes>.+?) episodes per trial, eval seed (?P<seed>\S+)\. "
    r"Trials: (?P<counts>.*)\.$")


_ENTRY = re.compile(rf"(?P<eta>\d+\.\d+)(?: \((?P<steps>\d+) steps\))?: {_SCORE}$")


def _table(lines: list[str], heading: str) -> list[list[str]]:
    """The body rows of the first markdown table after ``heading``, as stripped cells."""
    rows: list[list[str]] = []
    for line in lines[lines.index(heading) + 1:]:
        if line.startswith("|"):
            rows.append([c.strip() for c in line.strip()[1:-1].split("|")])
        elif rows:
            break
    return rows[2:]  # below the header and the |---| line


def _value(text: str) -> float | None:
    return None if text == "-" else float(text)


def _shown_attrs(score: str, success: str, seconds: str) -> dict[str, Any]:
    """The user attributes a report row shows; one it says is not recorded stays absent."""
    score_text, _, se = score.partition(" +- ")
    attrs = {"score": float(score_text)}
    for key, text in (("score_se", se), ("success_rate", success), ("decision_seconds", seconds)):
        if text != NOT_RECORDED:
            attrs[key] = _value(text)
    return attrs


def _narrow_full_budget_scores(lines: list[str], space: dict[str, Any],
                               best_of: dict[tuple[str, int, int], dict[str, Any]]) -> None:
    """A full-budget score rounded to 3 decimals can move its 95% bar by 0.001 in a rewritten
    report. The report's bar narrows the score: store the middle of what both allow, and
    the interval as ``score_bounds``."""
    full = (max(space["T"]), max(space["H"]))
    for p, score, bar, *_ in _table(lines, "Against 95% of its own full-budget score:"):
        trial = best_of.get((p, *full))
        if trial is None or "-" in (score, bar):
            continue
        lo = max(float(score) - 5e-4, (float(bar) - 5e-4) / 0.95)
        hi = min(float(score) + 5e-4, (float(bar) + 5e-4) / 0.95)
        if lo < hi:
            trial["score"] = round((lo + hi) / 2, 6)
            trial["score_bounds"] = [round(lo, 6), round(hi, 6)]


def parse_report(text: str) -> dict[str, Any]:
    """What a study report written by ``write_report`` records: the study's name and setup,
    its trial counts by state, and every complete trial it shows, with the trial number
    where the report gives it (its best trials) and None elsewhere."""
    lines = text.splitlines()
    name = re.fullmatch(r"# Halved-horizon study `(.+)`", lines[0]).group(1)
    head = next(m for m in map(_HEADER.match, lines) if m)
    space = json.loads(next(x for x in lines if x.startswith("Search space: "))[14:])
    if "## Best trials" not in lines or any(x.startswith("## Pareto front") for x in lines):
        raise ValueError("only a single-objective report with completed trials can be parsed")
    episodes = head["episodes"]
    setup = {"maze": head["maze"], "budget": head["budget"],
             "overrides": [] if head["overrides"] == "none" else head["overrides"].split(" "),
             "space": space, "episodes": None if episodes == "the budget default of"
             else int(episodes), "eval_seed": int(head["seed"]), "multi_objective": False,
             "cost": None}
    counts = {state: int(n) for n, state in (c.split(" ") for c in head["counts"].split(", "))}
    shown = []
    for n, p, t, h, eta, steps, score, success, seconds, model in _table(lines, "## Best trials"):
        shown.append({"number": int(n), "parameterization": p, "T": int(t), "H": int(h),
                      "eta": float(eta), "sampling_steps": int(steps),
                      **_shown_attrs(score, success, seconds),
                      **({} if model == NOT_RECORDED else {"trained": model == "trained"})})
    trials, fractions, best_of = [], space["sampling_fraction"], {}
    for p, t, h, best, best_eta, success, seconds, every in _table(
            lines, "## Every (param, T, H) completed"):
        cell = {"parameterization": p, "T": int(t), "H": int(h)}
        best_attrs = {**_shown_attrs(best, success, seconds), "eta": float(best_eta)}
        for entry in every.split(", "):
            m = _ENTRY.match(entry)
            trial = {**cell, "eta": float(m["eta"]), "score": float(m[3])}
            if m["steps"]:
                trial["sampling_steps"] = int(m["steps"])
            elif len(fractions) == 1:  # the one sampling fraction fixes the steps
                trial["sampling_steps"] = max(1, round(fractions[0] * trial["T"]))
            same = next((s for s in shown if all(s.get(k) == v for k, v in trial.items())), None)
            is_best = (p, trial["T"], trial["H"]) not in best_of and all(
                best_attrs[k] == trial[k] for k in ("eta", "score"))  # ties: the first
            if same is not None:
                shown.remove(same)
                trial = same
            elif is_best:  # the cell's best shows what its other trials do not
                trial = {**best_attrs, **trial, "number": None}
            else:
                trial["number"] = None
            if is_best:
                best_of[(p, trial["T"], trial["H"])] = trial
            trials.append(trial)
    if shown:
        raise ValueError(f"best trials missing from the table of every cell: {shown}")
    if len(trials) != counts.get("complete", 0):
        raise ValueError(f"{len(trials)} complete trials in the tables, the header says "
                         f"{counts.get('complete', 0)}")
    _narrow_full_budget_scores(lines, space, best_of)
    return {"name": name, "setup": setup, "counts": counts, "trials": trials}


def _rebuilt_trial(t: dict[str, Any], space: dict[str, Any],
                   source: str) -> optuna.trial.FrozenTrial:
    dists: dict[str, optuna.distributions.BaseDistribution] = {
        "parameterization": optuna.distributions.CategoricalDistribution(
            space["parameterization"]),
        "T": optuna.distributions.CategoricalDistribution(space["T"]),
        "H": optuna.distributions.CategoricalDistribution(space["H"]),
        "eta": optuna.distributions.FloatDistribution(*space["eta"]),
    }
    params = {k: t[k] for k in dists}
    fractions = space["sampling_fraction"]
    if len(fractions) > 1:  # a searched fraction, as suggest() draws it
        f = [f for f in fractions if max(1, round(f * t["T"])) == t.get("sampling_steps")]
        if f:
            dists["sampling_fraction"] = optuna.distributions.CategoricalDistribution(fractions)
            params["sampling_fraction"] = f[0]
    attrs = {k: t[k] for k in ("score_se", "success_rate", "sampling_steps",
                               "decision_seconds", "trained", "score_bounds") if k in t}
    return optuna.trial.create_trial(
        value=t["score"], params=params, distributions={k: dists[k] for k in params},
        user_attrs={**attrs, "rebuilt_from": source, "number_recorded": t["number"] is not None})


def rebuild_from_report(text: str, storage: str | optuna.storages.BaseStorage, source: str,
                        report_commit: str | None = None, note: str | None = None) -> optuna.Study:
    """Create the study a report describes, in a new study of ``storage``, with Optuna's
    public API: its setup, every complete trial the report shows (numbered as the report
    numbers it) and a parameterless trial for each failed or pruned one. Trials the report
    gives no number take the free numbers in (parameterization, eta, T, H) order, which is
    how the cross design enqueues its cells; failed and pruned trials take the numbers left.
    Every trial carries ``rebuilt_from`` and ``number_recorded``; the study, ``rebuilt``."""
    report = parse_report(text)
    space, counts = report["setup"]["space"], report["counts"]
    if set(counts) - {"complete", "fail", "pruned"}:
        raise ValueError(f"the report was written while trials were unfinished: {counts}")
    total = sum(counts.values())
    slots: list[optuna.trial.FrozenTrial | None] = [None] * total
    unnumbered = []
    for t in report["trials"]:
        if t["number"] is None:
            unnumbered.append(t)
        else:
            slots[t["number"]] = _rebuilt_trial(t, space, source)
    order = {p: i for i, p in enumerate(space["parameterization"])}
    unnumbered.sort(key=lambda t: (order[t["parameterization"]], t["eta"], t["T"], t["H"]))
    rest = [*(_rebuilt_trial(t, space, source) for t in unnumbered),
            *(optuna.trial.create_trial(state=state, user_attrs={
                "rebuilt_from": source, "number_recorded": False})
              for state in (TrialState.FAIL, TrialState.PRUNED)
              for _ in range(counts.get(state.name.lower(), 0)))]
    free = [i for i, s in enumerate(slots) if s is None]
    for i, trial in zip(free, rest, strict=True):
        slots[i] = trial
    study = optuna.create_study(storage=storage, study_name=report["name"], direction="maximize")
    study.set_user_attr("setup", report["setup"])
    numbered = sorted(t["number"] for t in report["trials"] if t["number"] is not None)
    study.set_user_attr("rebuilt", {
        "from": source, "report_commit": report_commit,
        "why": "the original storage was lost: its SQLite file was not committed, the report was",
        "lacks": REBUILD_LACKS,
        "numbers": f"trials {numbered} are numbered as the report numbers them; the others "
                   "(number_recorded false) take the free numbers in (parameterization, eta, "
                   "T, H) order, then failed and pruned trials (without parameters)",
        **({"note": note} if note else {})})
    for trial in slots:  # add_trial numbers trials in the order they are added
        study.add_trial(trial)
    return study


def _git_commit(path: Path) -> str | None:
    """The last commit of ``path``, or None outside a git checkout."""
    try:
        out = subprocess.run(["git", "log", "-1", "--format=%H", "--", path.name], check=True,
                             capture_output=True, text=True, cwd=path.parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None
    return out or None


def rebuild_command(args: argparse.Namespace) -> Path:
    """``--rebuild-from-report``: the storage of a study whose storage was lost, from its
    report; refused when the storage already has the study."""
    report = (args.results_dir / f"{args.study}.md" if args.rebuild_from_report is True
              else Path(args.rebuild_from_report))
    path = report.resolve()
    source = str(path.relative_to(Path.cwd()) if path.is_relative_to(Path.cwd()) else path)
    text = report.read_text()
    if parse_report(text)["name"] != args.study:
        raise SystemExit(f"{report} is the report of another study than {args.study!r}")
    url = storage_url(args)
    if args.storage is None:
        writable_dir(args.results_dir, "--results-dir")  # where the SQLite file goes
    storage = open_storage(args, url)
    try:
        optuna.load_study(study_name=args.study, storage=storage)
    except KeyError:
        pass
    else:
        raise SystemExit(f"study {args.study!r} is in {shown_url(url)} already; not rebuilt")
    rebuild_from_report(text, storage, source, _git_commit(path), args.rebuild_note)
    compact_sqlite(url)
    log.info("rebuilt %s in %s; --report-only writes its report", args.study, shown_url(url))
    return sqlite_file(url) or report
