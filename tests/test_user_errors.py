"""A user's mistake is one line on stderr and exit code 2, never a traceback, and it is
caught before any work (nothing trained, generated or written)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vdiff.cli import main
from vdiff.config import load_config


def _one_line_error(capsys, argv: list[str]) -> str:
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith("vdiff: error: ")
    return err


@pytest.fixture
def a_file(tmp_path: Path) -> Path:
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


def test_override_that_is_not_yaml(capsys):
    err = _one_line_error(capsys, ["train", "budget=smoke", "model.dim_mults=[1,2"])
    assert "model.dim_mults" in err and "YAML" in err


def test_run_dir_under_a_file_is_refused_before_training(capsys, a_file):
    err = _one_line_error(capsys, ["train", "budget=smoke", f"run_dir={a_file}/runs"])
    assert "run_dir" in err and "a file stands where a folder is needed" in err


def test_a_run_that_exists_is_a_refusal_not_a_crash(capsys, tmp_path, monkeypatch):
    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path / "data"))
    ckpt = tmp_path / "runs" / load_config(["budget=smoke"]).run_name / "checkpoints"
    ckpt.mkdir(parents=True)
    (ckpt / "last.ckpt").write_bytes(b"")
    err = _one_line_error(capsys, ["train", "budget=smoke", f"run_dir={tmp_path / 'runs'}"])
    assert "resume=true" in err


@pytest.mark.parametrize("out", ["{file}/x.json", "{dir}"])
def test_eval_output_paths_are_checked_before_evaluating(capsys, a_file, tmp_path, out):
    path = out.format(file=a_file, dir=tmp_path)
    err = _one_line_error(capsys, ["eval", str(tmp_path / "missing.ckpt"), "--out", path])
    assert "--out" in err  # refused for the output, before the checkpoint is even read


def test_eval_num_envs_zero_is_refused(capsys, tmp_path):
    err = _one_line_error(capsys, ["eval", str(tmp_path / "x.ckpt"), "--num-envs", "0"])
    assert "--num-envs" in err


@pytest.mark.parametrize("out", ["{file}/x.hdf5", "{dir}"])
def test_data_generate_output_is_checked_before_generating(capsys, a_file, tmp_path, out):
    err = _one_line_error(capsys, ["data", "generate", "umaze", "--steps", "100000",
                                   "--out", out.format(file=a_file, dir=tmp_path)])
    assert "--out" in err


def _tiny_checkpoint(path: Path, *described: str) -> Path:
    """An untrained smoke system saved as a checkpoint whose config says ``described``."""
    import torch

    from vdiff.config import config_to_dict, load_config
    from vdiff.data.normalizers import LimitsNormalizer
    from vdiff.training.system import DiffuserSystem

    cfg = load_config(["budget=smoke"])
    norm = LimitsNormalizer(6).fit(torch.stack([torch.zeros(6), torch.ones(6)]))
    system = DiffuserSystem(config_to_dict(cfg), 2, 4, norm)
    meta = {"config": config_to_dict(load_config(["budget=smoke", *described])),
            "action_dim": 2, "obs_dim": 4, "normalizer": cfg.data.normalizer}
    torch.save({"state_dict": system.state_dict(), "vdiff": meta, "global_step": 1}, path)
    return path


def test_a_checkpoint_of_another_network_is_one_line(capsys, tmp_path):
    path = _tiny_checkpoint(tmp_path / "other.ckpt", "model.dim=16")
    err = _one_line_error(capsys, ["eval", str(path), "--episodes", "1"])
    assert "do not fit the model its config describes" in err


def test_plan_refuses_a_start_outside_the_maze(capsys, tmp_path):
    path = _tiny_checkpoint(tmp_path / "tiny.ckpt")
    err = _one_line_error(capsys, ["plan", str(path), "--start", "100,100", "--goal", "1,1",
                                   "--out", str(tmp_path / "plan.png")])
    assert "--start 100,100: not a free position of maze2d-umaze-v1" in err
    assert not (tmp_path / "plan.png").exists()


def test_unknown_table_column(capsys):
    err = _one_line_error(capsys, ["reproduce-table", "--columns", "nope", "--table-only"])
    assert "nope" in err and "vd_mppi" in err


def test_a_dataset_of_another_maze_is_refused(capsys, tmp_path, monkeypatch):
    from vdiff.data.generate import generate_dataset

    path = generate_dataset("umaze", steps=2000, out=str(tmp_path / "maze2d-umaze-v1.hdf5"),
                            progress=False)
    capsys.readouterr()  # what generating printed (gymnasium-robotics' registration warnings)
    err = _one_line_error(capsys, ["train", "budget=smoke", "maze=medium", f"data.path={path}",
                                   f"run_dir={tmp_path / 'runs'}"])
    assert "a umaze dataset, but the run is maze=medium" in err


def test_a_checkpoint_that_would_run_code_is_refused_naming_the_global(capsys, tmp_path):
    import torch

    class Payload:
        def __reduce__(self):
            return (print, ("this must never print",))

    path = tmp_path / "evil.ckpt"
    torch.save({"state_dict": {}, "x": Payload()}, path)
    err = _one_line_error(capsys, ["eval", str(path), "--episodes", "1"])
    assert "holds objects vdiff does not load" in err and "blocked global: print" in err
    assert "weights_only" not in err and "this must never print" not in capsys.readouterr().out
