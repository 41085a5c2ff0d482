"""`vdiff baseline NAME MAZE budget=smoke`: trains, evaluates, writes eval.json (the
`vdiff eval` format) to the run folder and stdout, on every maze."""

import json

import pytest

from vdiff.cli import main

RESULT_KEYS = {"config", "commit", "train_seed", "eval_seed", "episodes", "wall_seconds",
               "privileged", "score_mean", "score_se", "return_mean", "returns", "env_id"}


def run_cli(capsys, *argv):
    assert main(["baseline", *argv]) == 0
    return json.loads(capsys.readouterr().out)


def test_iql_umaze_smoke_writes_the_result(capsys, tmp_path, data_dir, smoke_dataset, monkeypatch):
    smoke_dataset("umaze")  # the smoke budget's dataset, generated once for the session
    monkeypatch.setenv("VDIFF_DATA_DIR", str(data_dir))
    data = run_cli(capsys, "iql", "umaze", "budget=smoke", f"run_dir={tmp_path}",
                   "train.progress=false", "eval.progress=false")
    run = tmp_path / "umaze/iql-smoke/seed0"
    assert json.loads((run / "eval.json").read_text()) == data
    assert RESULT_KEYS <= set(data) and data["privileged"] is False
    assert data["paper_score"] == 0.474  # Table I's IQL on U-Maze, beside ours
    assert data["episodes"] == len(data["returns"]) == 4 and data["train_finished"]
    assert (run / "config.yaml").is_file() and (run / "checkpoints/last.pt").is_file()
    again = run_cli(capsys, "iql", "umaze", "budget=smoke", f"run_dir={tmp_path}",
                    "train.progress=false", "eval.progress=false")
    assert again == data  # nothing left to do: the same result


@pytest.mark.parametrize("maze", ["medium", "large"])
@pytest.mark.parametrize("name", ["mppi", "cql", "iql"])
def test_medium_and_large_run_with_the_smoke_budget(name, maze, capsys, tmp_path, smoke_dataset):
    data = run_cli(capsys, name, maze, "budget=smoke", f"run_dir={tmp_path}",
                   f"data.path={smoke_dataset(maze)}", "eval.episodes=2",
                   "train.progress=false", "eval.progress=false")
    assert data["maze"] == maze and data["planner"] == name and len(data["returns"]) == 2
    assert data["privileged"] is (name == "mppi") and data["paper_score"] > 0
    assert (tmp_path / maze / f"{name}-smoke/seed0/eval.json").is_file()


def test_show_config_and_errors(capsys):
    assert main(["baseline", "mppi", "umaze", "budget=paper", "--show-config"]) == 0
    assert "run folder: runs/umaze/mppi-paper/seed0" in capsys.readouterr().out
    assert main(["baseline", "iql", "umaze", "iql.nope=1"]) == 2
    assert "iql.nope" in capsys.readouterr().err
