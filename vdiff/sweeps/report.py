"""The study's report from its storage: best trials, the smallest T and H reaching 95% of
the full-budget score, per-cell tables and the plots (the Pareto front is Optuna's own plot;
score against T and H is ours, best over eta with its SE per parameterization, which
Optuna's slice plot does not draw). Rows come from the trials themselves, not
``trials_dataframe()``: that needs pandas, which nothing else here uses, and its numpy
values would need converting back for JSON."""

from __future__ import annotations

import json
import logging
import math
import warnings
from pathlib import Path
from typing import Any

import optuna
from optuna.trial import TrialState

from vdiff import markdown
from vdiff.atomic import write_text_atomic
from vdiff.sweeps.storage import shown_url

log = logging.getLogger("vdiff.sweeps")

def _rows(study: optuna.Study) -> list[dict[str, Any]]:
    rows = []
    for t in study.get_trials(deepcopy=False, states=(TrialState.COMPLETE,)):
        if t.values is None:
            continue
        rows.append({"number": t.number, **t.params, "score": t.values[0],
                     "cost": t.values[1] if len(t.values) > 1 else None, **t.user_attrs})
    return rows


def best_by_cell(rows: list[dict[str, Any]]) -> dict[tuple[str, int, int], dict[str, Any]]:
    """The best trial (over eta and sampling steps: knobs that need no retraining) of each
    (parameterization, T, H)."""
    best: dict[tuple[str, int, int], dict[str, Any]] = {}
    for r in rows:
        key = (r["parameterization"], r["T"], r["H"])
        if key not in best or r["score"] > best[key]["score"]:
            best[key] = r
    return best


def smallest_reaching(rows: list[dict[str, Any]], space: dict[str, Any],
                      fraction: float = 0.95) -> dict[str, dict[str, Any]]:
    """For each parameterization: the full-budget score (the best at the largest T and H of
    the study), and the smallest T (at the full H), the smallest H (at the full T) and the
    cheapest (T, H) by T * H whose best score reaches ``fraction`` of it, against its own
    full-budget score ("own") and against the best full-budget score of all ("common")."""
    cells = best_by_cell(rows)
    t_full, h_full = max(space["T"]), max(space["H"])
    full = {p: cells[(p, t_full, h_full)]["score"] for p in space["parameterization"]
            if (p, t_full, h_full) in cells}
    common = max(full.values()) if full else None
    answer: dict[str, dict[str, Any]] = {}
    for p in space["parameterization"]:
        tried = {(t, h): c["score"] for (q, t, h), c in cells.items() if q == p}
        entry: dict[str, Any] = {"full": full.get(p), "tried": tried}
        for bar_name, ref in (("own", full.get(p)), ("common", common)):
            if ref is None or ref <= 0:
                entry[bar_name] = None
                continue
            bar = fraction * ref
            ok = {th: s for th, s in tried.items() if s >= bar}
            t_ok = sorted(t for (t, h) in ok if h == h_full)
            h_ok = sorted(h for (t, h) in ok if t == t_full)
            entry[bar_name] = {
                "bar": bar,
                "T": t_ok[0] if t_ok else None,
                "T_untried_below": [t for t in space["T"] if t_ok and t < t_ok[0]
                                    and (t, h_full) not in tried],
                "H": h_ok[0] if h_ok else None,
                "H_untried_below": [h for h in space["H"] if h_ok and h < h_ok[0]
                                    and (t_full, h) not in tried],
                "cheapest": min(ok, key=lambda th: (th[0] * th[1], th)) if ok else None,
            }
        answer[p] = entry
    return answer


def _plot(rows: list[dict[str, Any]], space: dict[str, Any], axis: str, path: Path) -> None:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(5.5, 3.8), layout="constrained")
    ax = fig.add_subplot()
    other = "H" if axis == "T" else "T"
    for i, p in enumerate(space["parameterization"]):
        mine = [r for r in rows if r["parameterization"] == p]
        if not mine:
            continue
        color = f"C{i}"
        ax.scatter([r[axis] for r in mine], [r["score"] for r in mine], color=color, alpha=0.35,
                   s=18)
        xs = sorted({r[axis] for r in mine})
        best = [max((r for r in mine if r[axis] == x), key=lambda r: r["score"]) for x in xs]
        ax.errorbar(xs, [r["score"] for r in best], yerr=[r.get("score_se") or 0 for r in best],
                    fmt="-o", capsize=3, color=color, label=f"{p} (best over {other}, eta; +- SE)")
    ax.set_xscale("log", base=2)
    ax.set_xticks(space[axis], [str(v) for v in space[axis]])
    ax.set_xlabel({"T": "diffusion steps T (training and sampling)", "H": "horizon H"}[axis])
    ax.set_ylabel("normalized score")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.savefig(path, dpi=110)


def _plot_front(study: optuna.Study, cost: str, path: Path) -> None:
    """Optuna's own Pareto-front plot of a two-objective study (every trial, the front marked)."""

    import matplotlib.pyplot as plt
    from optuna.visualization.matplotlib import plot_pareto_front

    with warnings.catch_warnings():  # optuna marks its matplotlib backend experimental
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        ax = plot_pareto_front(study, target_names=["normalized score", f"{cost} per decision"])
    ax.figure.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(ax.figure)


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


NOT_RECORDED = "not recorded"


def _attr(r: dict[str, Any], key: str, digits: int = 3) -> str:
    """A user attribute for the report; a study rebuilt from its report lacks some (every
    trial that ran sets them all)."""
    return _fmt(r[key], digits) if key in r else NOT_RECORDED


def _trained(r: dict[str, Any]) -> str:
    if "trained" not in r:
        return NOT_RECORDED
    return "trained" if r["trained"] else "reused"


def _trial_line(r: dict[str, Any]) -> str:
    return markdown.row([r["number"], r["parameterization"], r["T"], r["H"], f"{r['eta']:.2f}",
                         r.get("sampling_steps", "-"), f"{r['score']:.3f} +- {_attr(r, 'score_se')}",
                         _attr(r, "success_rate", 2), _attr(r, "decision_seconds", 4), _trained(r)])


TRIAL_HEADER = "\n".join(markdown.table(["trial", "param", "T", "H", "eta", "sampling steps", "score +- SE",
                                         "success", "s / decision", "model"]))


def _answer_lines(answer: dict[str, dict[str, Any]], space: dict[str, Any]) -> list[str]:
    t_full, h_full = max(space["T"]), max(space["H"])
    lines = []
    for bar_name, title in (("own", "95% of its own full-budget score"),
                            ("common", "95% of the best full-budget score of any parameterization")):
        body = []
        for p, entry in answer.items():
            res = entry[bar_name]
            if entry["full"] is None:
                body.append([p, "-", "-", f"not determined: no completed trial at T = {t_full}, H = {h_full}",
                             "", ""])
                continue
            if res is None:
                body.append([p, f"{entry['full']:.3f}", "-", "not determined: the reference score is <= 0", "", ""])
                continue

            def smallest(key: str, res=res) -> str:
                if res[key] is None:
                    return "not reached"
                untried = res[f"{key}_untried_below"]
                note = f" (not determined below: {untried} untried)" if untried else ""
                return f"{res[key]}{note}"

            cheap = res["cheapest"]
            body.append([p, f"{entry['full']:.3f}", f"{res['bar']:.3f}", smallest("T"), smallest("H"),
                         cheap if cheap else "not reached"])
        lines += [f"Against {title}:", "",
                  *markdown.table(["param", "full-budget score", "bar", f"smallest T (H = {h_full})",
                                   f"smallest H (T = {t_full})", "cheapest (T, H) by T x H"], body), ""]
    return lines


def _cell_lines(rows: list[dict[str, Any]]) -> list[str]:
    """Every (param, T, H) tried: its best trial and the scores of all its trials."""
    body = []
    for (p, t, h), best in sorted(best_by_cell(rows).items()):
        mine = sorted((r for r in rows if (r["parameterization"], r["T"], r["H"]) == (p, t, h)),
                      key=lambda r: r["eta"])
        several = len({r.get("sampling_steps") for r in mine}) > 1

        def label(r: dict[str, Any], several: bool = several) -> str:
            return f"{r['eta']:.2f}" + (f" ({r.get('sampling_steps')} steps)" if several else "")

        every = ", ".join(f"{label(r)}: {r['score']:.3f}" for r in mine)
        body.append([p, t, h, f"{best['score']:.3f} +- {_attr(best, 'score_se')}", f"{best['eta']:.2f}",
                     _attr(best, "success_rate", 2), _attr(best, "decision_seconds", 4), every])
    return ["## Every (param, T, H) completed", "",
            *markdown.table(["param", "T", "H", "best score +- SE", "its eta", "success", "s / decision",
                             "every trial (eta [sampling steps]: score)"], body), ""]


def write_report(study: optuna.Study, out_dir: Path, url: str) -> Path:
    """``<out_dir>/<study>.md`` with the best trials, the answer and two PNG plots beside it."""
    out_dir.mkdir(parents=True, exist_ok=True)
    setup = study.user_attrs.get("setup", {})
    space = setup.get("space")
    rows = _rows(study)
    name = study.study_name
    counts = {s.name.lower(): len(study.get_trials(deepcopy=False, states=(s,)))
              for s in TrialState}
    lines = [f"# Halved-horizon study `{name}`", "",
             f"Maze `{setup.get('maze')}`, budget `{setup.get('budget')}`, overrides "
             f"`{' '.join(setup.get('overrides', [])) or 'none'}`; evaluation "
             f"{setup.get('episodes') or 'the budget default of'} episodes per trial, eval seed "
             f"{setup.get('eval_seed')}. Trials: "
             + ", ".join(f"{v} {k}" for k, v in counts.items() if v) + ".", "",
             "Search space: " + (json.dumps({k: v for k, v in space.items()}) if space else "?"),
             "", f"Storage `{shown_url(url)}`; this page is rewritten at the end of every run "
             f"(`python sweeps/horizon.py --study {name} --report-only` rewrites it alone); "
             f"watch the study live with `optuna-dashboard {shown_url(url)}`.", ""]
    rebuilt = study.user_attrs.get("rebuilt")
    if rebuilt:
        lines += [f"This storage was rebuilt from `{rebuilt['from']}` ({rebuilt['why']}); "
                  f"it lacks {rebuilt['lacks']}.", ""]
    if not rows or not space:
        lines.append("No completed trials yet.")
    else:
        multi = setup.get("multi_objective")
        if multi:
            cost = setup.get("cost")
            lines += [f"## Pareto front (score max, {cost} per decision min)", "", TRIAL_HEADER]
            front = sorted(study.best_trials, key=lambda t: t.values[1])
            by_number = {r["number"]: r for r in rows}
            lines += [_trial_line(by_number[t.number]) for t in front if t.number in by_number]
            png = out_dir / f"{name}_pareto_front.png"
            _plot_front(study, cost, png)
            lines += ["", f"![Pareto front]({png.name})", ""]
        lines += ["## Best trials", "", TRIAL_HEADER]
        lines += [_trial_line(r) for r in sorted(rows, key=lambda r: -r["score"])[:10]]
        lines += ["", "## Smallest T and H reaching 95% of the full-budget score", "",
                  f"Full budget: T = {max(space['T'])}, H = {max(space['H'])} (the largest in the "
                  "study). Each (param, T, H) counts with its best trial over eta and sampling "
                  "steps (they need no retraining); scores are means over the episodes, compare "
                  "them with their SE in the tables above. A (T, H) that was never tried cannot "
                  "be ruled in or out.", ""]
        answer = smallest_reaching(rows, space)
        lines += _answer_lines(answer, space)
        lines += _cell_lines(rows)
        for axis in ("T", "H"):
            png = out_dir / f"{name}_score_vs_{axis}.png"
            _plot(rows, space, axis, png)
            lines += [f"![score against {axis}]({png.name})", ""]
    path = out_dir / f"{name}.md"
    write_text_atomic(path, "\n".join(lines).rstrip() + "\n")  # a lost study is rebuilt from it
    return path
