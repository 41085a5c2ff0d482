"""train.init_from: a model grown over several runs (vdiff.lineage)."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from vdiff.checkpoints import load_checkpoint_dict, read_release
from vdiff.checkpoints import sha256 as file_sha256
from vdiff.cli import main
from vdiff.config import ConfigError, load_config
from vdiff.lineage import resolve_init, total_training
from vdiff.release import release_checkpoint
from vdiff.training.train import run_dir, train


def _smoke(tmp_path: Path, *extra: str):
    return load_config(["budget=smoke", f"run_dir={tmp_path / 'runs'}", "train.progress=false",
                        "eval.final_episodes=0", "eval.enabled=false", *extra])


@pytest.fixture(scope="module")
def start(tmp_path_factory, data_dir) -> Path:
    """A released smoke model at H = 32: the first link of a chain."""
    tmp = tmp_path_factory.mktemp("start")
    metrics = train(_smoke(tmp))
    out = tmp / "start.safetensors"
    release_checkpoint(metrics["checkpoint"], out)
    return out


def test_a_continued_run_starts_from_the_release_at_a_new_horizon(tmp_path, start):
    cfg = _smoke(tmp_path, f"train.init_from={start}", "maze.horizon=64", "train.max_steps=4")
    resolved = resolve_init(cfg)
    assert resolved.train.init_sha256 == file_sha256(start)
    # the start's content names the run folder: another start is another run
    assert run_dir(resolved) != run_dir(resolve_init(_smoke(tmp_path, "maze.horizon=64",
                                                            "train.max_steps=4")))
    start_w = {k.removeprefix("model."): v for k, v in read_release(start)["state_dict"].items()
               if k.startswith("model.")}
    seen = {}

    import lightning as L

    class First(L.Callback):  # the weights the first optimizer step starts from
        def on_train_batch_start(self, trainer, pl_module, batch, batch_idx):
            if not seen:
                seen.update({k: v.clone() for k, v in pl_module.model.state_dict().items()})

    metrics = train(cfg, extra_callbacks=[First()])
    assert set(seen) == set(start_w) and all(torch.equal(seen[k], start_w[k]) for k in seen)
    ckpt = load_checkpoint_dict(metrics["checkpoint"])
    assert ckpt["vdiff"]["config"]["maze"]["horizon"] == 64
    assert ckpt["vdiff"]["config"]["train"]["init_sha256"] == file_sha256(start)
    link = ckpt["vdiff"]["chain"][0]
    assert link["sha256"] == file_sha256(start) and link["global_step"] == 60
    assert link["horizon"] == 32 and link["train_seconds"] > 0
    # the release carries the chain: 60 steps of the start and 4 of this run
    out = tmp_path / "next.safetensors"
    meta = release_checkpoint(metrics["checkpoint"], out)
    assert meta["chain"] == ckpt["vdiff"]["chain"]
    steps, seconds = total_training(meta)
    assert steps == 64 and seconds > link["train_seconds"]
    # a third run from the second release sees both links, nearest first
    third = resolve_init(_smoke(tmp_path, f"train.init_from={out}"))
    from vdiff.lineage import chain_of

    assert [c["sha256"] for c in chain_of(third.train.init_from)] == [file_sha256(out),
                                                                      file_sha256(start)]


@pytest.mark.parametrize(("words", "says"), [
    (["maze=medium"], "is a model of maze.name='umaze', this run has maze.name='medium'"),
    (["model.dim=16"], "model.dim=8, this run has model.dim=16"),
    (["model.dim_mults=[1,2,4]"], "model.dim_mults=[1, 2]"),
    (["train.init_sha256=" + "a" * 64], "not the aaaa"),
    (["train.init_sha256=abc"], "must be a sha256"),
])
def test_a_start_of_another_maze_network_or_content_is_refused_in_one_line(tmp_path, start,
                                                                           words, says, capsys):
    with pytest.raises(ConfigError, match="train.init_"):
        resolve_init(_smoke(tmp_path, f"train.init_from={start}", *words))
    assert main(["train", "budget=smoke", f"run_dir={tmp_path / 'runs'}",
                 f"train.init_from={start}", *words]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and says in err[0], err
    assert not (tmp_path / "runs").exists()  # refused before any work


def test_unreadable_or_missing_starts_are_refused_in_one_line(tmp_path, capsys):
    junk = tmp_path / "junk.ckpt"
    junk.write_bytes(b"\x00" * 40)
    for path, says in ((junk, "not a loadable vdiff checkpoint"), (tmp_path / "no.ckpt", "no such file")):
        assert main(["train", "budget=smoke", f"run_dir={tmp_path / 'runs'}",
                     f"train.init_from={path}"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and err[0].startswith("vdiff: error: train.init_from:") and says in err[0]
    assert main(["train", "budget=smoke", "train.init_sha256=" + "1" * 64]) == 2
    assert "give train.init_from too" in capsys.readouterr().err


def test_the_table_dry_run_shows_a_continued_cell_s_chain(tmp_path, start, capsys):
    """A table column trained from a start model: the dry run names the start, its steps
    and horizon, before anything is trained."""
    from vdiff.lineage import chain_of, chain_text

    text = chain_text(chain_of(start))
    assert str(start) in text and "60 steps at H = 32, v, T = 8" in text
    assert text.endswith("min") and "; 60 steps before this run" in text
    assert main(["reproduce-table", "dry_run=true", "mazes=umaze", "columns=vd", "seeds=1",
                 "budget=smoke", f"records_dir={tmp_path / 'records'}",
                 f"releases_dir={tmp_path / 'releases'}", f"run_dir={tmp_path / 'runs'}",
                 f"train.init_from={start}"]) == 0
    out = capsys.readouterr().out
    assert f"  continues {str(start)} (sha256 {file_sha256(start)[:12]}, 60 steps" in out
