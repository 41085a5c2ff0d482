"""The benchmarks' --quick modes run and produce positive numbers (no speed assertions: the
targets live in `make bench`; this only keeps the scripts from rotting)."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"_bench_{name}", BENCHMARKS / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_bench_eval_quick(tmp_path, capsys):
    out = tmp_path / "bench_eval.json"
    assert _load("bench_eval").main(["--quick", "--threads", "1", "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "decisions/s" in printed and "episodes/min" in printed and "target" in printed
    data = json.loads(out.read_text())
    assert data["quick"] is True
    rows = {(r["model"], r["k"], r["warm_start"] > 0): r for r in data["decisions"]}
    assert set(rows) == {("vdiff", 1, False), ("vdiff", 1, True), ("vdiff", 16, False),
                         ("vdiff", 16, True), ("diffuser", 1, False), ("diffuser", 16, False)}
    for row in rows.values():
        assert row["num_envs"] == 1 and row["planning_calls"] > 0
        for key in ("decisions_per_second", "ms_per_call", "plan_hz", "wall_seconds"):
            assert row[key] > 0, (row["model"], row["k"], key)
    # warm starts denoise fewer steps per replan than planning from noise
    assert rows["vdiff", 16, True]["denoise_steps_per_call"] < rows["vdiff", 16, False][
        "denoise_steps_per_call"]
    tput = data["throughput"]
    assert tput["one_at_a_time"]["num_envs"] == 1 and tput["batched"]["num_envs"] == 2
    for part in ("one_at_a_time", "batched"):
        assert tput[part]["episodes_per_minute"] > 0 and tput[part]["decisions_per_second"] > 0
    assert tput["speedup"] > 0 and data["target"]["best_k16"] > 0


def test_plan_arrival_finds_the_first_step_within_the_goal_radius():
    import numpy as np

    first_within = _load("plan_arrival").first_within
    goals = np.zeros((3, 2))
    xy = np.ones((3, 10, 2))
    xy[0, 4:] = 0.1  # arrives at step 4
    xy[1, 0] = 0.0  # starts at the goal
    assert first_within(xy, goals, missing=10).tolist() == [4, 0, 10]  # the third never arrives


def test_learned_scorer_agreement_runs_and_writes_its_rows(tmp_path, capsys):
    import torch

    from vdiff.dynamics import save_dynamics
    from vdiff.models.dynamics import DynamicsEnsemble

    torch.manual_seed(0)
    path = save_dynamics(tmp_path / "m.safetensors", DynamicsEnsemble(4, 2, 2, (8,)), {"maze": "umaze"})
    out = tmp_path / "agree.json"
    assert _load("learned_scorer_agreement").main(
        [str(path), "--episodes", "6", "--k", "3", "--weights", "0", "--json", str(out)]) == 0
    rows = json.loads(out.read_text())
    assert set(rows) == {"random pick", "learned, weight 0", "learned without map, weight 0"}
    for row in rows.values():
        assert row["regret_steps"] >= 0 and 0 <= row["picks_a_best"] <= 1
    assert "regret" in capsys.readouterr().out


def test_learned_scorer_decisions_on_the_released_umaze_models(tmp_path):
    root = BENCHMARKS.parent / "releases" / "cpu" / "umaze"
    out = tmp_path / "decisions.json"
    assert _load("learned_scorer_decisions").main([
        str(root / "vd" / "seed0.safetensors"), str(root / "dynamics" / "seed0.safetensors"),
        "--episodes", "2", "--sigmas", "1.5", "--dilations", "0,2", "--levels", "0.5,0.1",
        "--level-sigmas", "1.5,2", "--fill-holes", "0.5", "--ensemble", "0.5",
        "--json", str(out)]) == 0
    data = json.loads(out.read_text())
    assert data["maze"] == "umaze" and data["k"] == 16 and data["episodes"] == 2
    # a grid grown by nothing is the released map: the same picks as its smooth contact
    assert data["learned_smooth_dilated0"] == data["learned_smooth1.5"]
    assert data["learned_smooth_level0.5"] == data["learned_smooth1.5"]  # the default level
    assert data["learned_smooth_sigma1.5_level0.1"] == data["learned_smooth_level0.1"]  # default blur
    # U-Maze's visited grid has no enclosed hole, and a one-level ensemble is that level
    assert data["learned_smooth_fill0.5"] == data["learned_smooth1.5"]
    assert data["learned_smooth_levels0.5_fill0.5"] == data["learned_smooth_levels0.5"] == data["learned_smooth1.5"]
    assert "learned_smooth_sigma2_level0.1" in data["false_stuck"]
    assert 0 <= data["false_stuck"]["learned_smooth_level0.1"] <= data["reaches_goal"]["reference"]
    for name in ("learned", "learned_closest", "learned_smooth_dilated2"):
        assert 0 <= data[name]["regret"] <= data["reference_best"]
        assert 0 <= data[name]["pick_is_best"] <= 1
    assert 0 <= data["reaches_goal"]["learned"] <= 1


def test_learned_scorer_audit_plays_the_episodes_unchanged_and_finds_no_regret_against_itself():
    """The audit only watches: with the audited scorer = the reference, every decision has
    zero regret, and the episodes return what the same planner returns unaudited."""
    from vdiff.config import load_config
    from vdiff.evaluation.runner import evaluate
    from vdiff.planning.build import build_policy
    from vdiff.planning.bundle import load_planner

    root = BENCHMARKS.parent / "releases" / "cpu" / "umaze"
    audit = _load("learned_scorer_audit")
    fast = ["eval.planner.k=4", "eval.sampling_steps=4"]
    model, dynamics = str(root / "vd" / "seed0.safetensors"), str(root / "dynamics" / "seed0.safetensors")
    # the model scorer takes none of the learned scorer's settings: each back at its default
    itself = audit.audit(model, dynamics, 2, 0, [
        *fast, "eval.planner.scorer.kind=model", "eval.planner.scorer.dynamics=null",
        "eval.planner.scorer.contact=axis", "eval.planner.scorer.contact_level=0.5",
        "eval.planner.scorer.contact_sigma=1.5"])
    assert len(itself["decisions"]) >= 2 * 9  # 300 steps, a replan every 32
    assert all(r["regret"] == 0 for r in itself["decisions"])
    learned = audit.audit(model, dynamics, 2, 0, fast)
    cfg = load_config(["maze=umaze", "budget=cpu", *audit.column_overrides(dynamics, "umaze"),
                       *fast]).eval
    assert cfg.planner.scorer.kind == "learned" and cfg.planner.scorer.dynamics == dynamics
    assert cfg.planner.scorer.contact_sigma == 2.0  # U-Maze's own blur (conf/table/paper.yaml)
    plain = evaluate(build_policy(load_planner(model), cfg, seed=0), "umaze", episodes=2, seed=0,
                     progress=False)
    assert learned["returns"] == plain.returns.tolist()
    assert all(0 <= r["regret"] <= r["reference_best"] for r in learned["decisions"])
    summary = audit.summarize(learned, [r + 10 for r in learned["returns"]])
    assert summary["return_gap_to_reference"]["mean"] == 10
    assert sum(b["decisions"] for b in summary["by_step"]) == len(learned["decisions"])
    # key=value may follow the options (argparse would refuse them there, exiting): the one
    # line about the bad --episodes comes back, not a usage error
    assert audit.main([model, dynamics, "--episodes", "0", "eval.planner.k=2"]) == 2


def test_bench_planners_times_a_table_column_as_its_cell_evaluates_it(tmp_path, capsys):
    """One U-Maze column on one episode at a few denoising steps: the row names the
    release the table's cell plans with and counts the denoiser's rows (K x steps x H per
    plan: 10 plans of K = 2, one cold of 2 steps, nine warm of 1, at H = 128)."""
    bench = _load("bench_planners")
    out = tmp_path / "bench.json"
    assert bench.main(["mazes=umaze", "columns=vd_mppi_model", "episodes=1", f"out={out}",
                       "eval.planner.sampling_steps=2", "eval.planner.k=2"]) == 0
    data = json.loads(out.read_text())
    (row,) = data["rows"]
    assert row["release"] == "releases/cpu/umaze/vd/seed0.safetensors" and row["k"] == 2
    assert row["sampling_steps"] == 2  # the planner's own steps, as the preset sets them
    assert row["planning_calls_per_episode"] == 10
    assert row["denoiser_rows_per_episode"] == 2 * 128 * (2 + 9 * 1)
    assert row["s_per_100_episodes"] > 0 and row["decision_ms"] > 0 and data["matmul_gflops"] > 0
    assert bench.main(["columns=mppi"]) == 2  # a baseline is no planner column
    assert "not planner columns" in capsys.readouterr().err


def test_time_to_arrival_refuses_bad_words_and_its_split_telescopes(capsys):
    """Its words (one error line, exit 2), and on a made-up U-Maze episode (a straight walk
    to the goal, replanned at step 32) plan + tracking + replans = arrival - oracle's."""
    import numpy as np

    tta = _load("time_to_arrival")
    assert tta.main(["mazes=umaze,maze9"]) == 2
    assert "unknown maze 'maze9'" in capsys.readouterr().err
    assert tta.main(["episodes=3"]) == 2 and "mazes= is needed" in capsys.readouterr().err
    assert tta.main(["mazes=umaze", "episodes=x"]) == 2
    starts, goals = tta.episodes_of("umaze", 4, seed=1)
    e = int(np.argmax(np.hypot(*(starts[:, :2] - goals).T)))  # the farthest start
    start, goal = starts[e, :2], goals[e]
    steps, a, h = 300, 2, 128
    walk = start + np.linspace(0, 1, 61)[:, None] * (goal - start)  # in the disk by step 60
    xy = np.concatenate([walk, np.repeat(goal[None], steps + 1 - len(walk), 0)])
    paths = np.concatenate([xy, np.zeros_like(xy)], 1)[None]
    plans = np.full((1, 2, h, a + 4), np.nan)
    for p, s in enumerate((0, 32)):  # each plan: from where the agent is, 40 rows to the goal
        rows = xy[s] + np.minimum(np.arange(h), 40)[:, None] / 40 * (goal - xy[s])
        plans[0, p, :, a:a + 2] = rows
    data = {"paths": paths, "plans": plans, "plan_steps": np.array([0, 32]),
            "goals": goals[e:e + 1], "returns": np.array([1.0]), "action_dim": a}
    (row,) = tta.split_episodes("umaze", data, 1, np.array([30]))
    assert row["arrival"] is not None and row["decisions_before_arrival"] == 2
    total = row["plan"] + row["tracking"] + row["replans"]
    assert abs(total - (row["arrival"] - 30)) < 0.2  # rounded to 0.1 each
