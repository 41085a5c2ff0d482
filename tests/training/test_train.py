"""End-to-end training on the smoke budget: checkpoints, EMA, resume after kill -9, NaN stop."""

from __future__ import annotations

import json
import re
from pathlib import Path

import lightning as L
import pytest
import torch

from vdiff.checkpoints import load_checkpoint_dict
from vdiff.config import load_config
from vdiff.planning.bundle import load_planner
from vdiff.training.system import NonFiniteLossError
from vdiff.training.train import RunExistsError, train


def _smoke(tmp_path: Path, *extra: str):
    return load_config(["budget=smoke", f"run_dir={tmp_path / 'runs'}", "train.progress=false",
                        *extra])


def test_smoke_training_writes_checkpoint_logs_and_eval(tmp_path, data_dir):
    cfg = _smoke(tmp_path)
    metrics = train(cfg)
    run = Path(metrics["run_dir"])
    assert metrics["global_step"] == cfg.train.max_steps
    assert (run / "config.yaml").is_file()
    events = list((run / "tensorboard").glob("events.out.tfevents.*"))
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logged = EventAccumulator(str(events[0]), size_guidance={"images": 0})
    logged.Reload()
    # each evaluation draws its plans and when they arrive against the expert and the oracle
    assert {"eval/plans", "eval/arrival"} <= set(logged.Tags()["images"])
    assert [e.step for e in logged.Images("eval/arrival")] == [30, 60]
    ckpt = load_checkpoint_dict(run / "checkpoints" / "last.ckpt")  # weights_only=True
    assert ckpt["vdiff"]["config"]["maze"]["name"] == "umaze"
    assert len(ckpt["vdiff"]["commit"]) >= 7
    # The EMA weights are the checkpoint's state_dict, the raw weights are kept beside them:
    # same tensors, other values (the EMA ran from step 10 every 2 steps at decay 0.995).
    ema = {k: v for k, v in ckpt["state_dict"].items() if k.startswith("model.")}
    raw = ckpt["current_model_state"]
    assert set(ema) <= set(raw) and len(ema) > 10
    weights = [k for k in ema if k.endswith(".weight") and ema[k].dtype.is_floating_point]
    assert all(ema[k].shape == raw[k].shape for k in ema)
    assert min((ema[k] - raw[k]).abs().max().item() for k in weights) > 1e-6
    # Planning loads the EMA weights
    system = load_planner(run / "checkpoints" / "last.ckpt")
    assert system.cfg == cfg
    loaded = system.state_dict()
    assert all(torch.equal(loaded[k], ema[k]) for k in ema)
    # One line per in-training evaluation (val_every 30 of 60 steps): the score curve
    history = [json.loads(line) for line in (run / "eval_history.jsonl").read_text().splitlines()]
    assert [h["step"] for h in history] == [30, 60]
    assert 0 < history[0]["train_seconds"] < history[1]["train_seconds"]
    assert all(h["planner"] == "open_loop" and h["privileged"] is False for h in history)
    assert all(h["knowledge"] == "none" for h in history)
    assert all(h["episodes"] == cfg.eval.episodes for h in history)
    ev = metrics["eval"]
    assert ev["episodes"] == cfg.eval.final_episodes
    assert 0.0 <= ev["success_rate"] <= 1.0
    saved = json.loads((run / "eval.json").read_text())
    assert saved["train_steps"] == cfg.train.max_steps and saved["train_seconds"] > 0
    # A second run into the same folder refuses instead of overwriting.
    with pytest.raises(RunExistsError):
        train(cfg)


def test_ema_follows_the_live_weights_until_ema_start(tmp_path, data_dir):
    """Before train.ema_start the average is the live weights (Diffuser copies them in until
    its EMA starts; Lightning's copy would keep the initial weights): validations and
    checkpoints there plan with the trained weights."""

    class Seen(L.Callback):  # after the EMA callback: validation runs on the average
        def __init__(self) -> None:
            self.pairs = []

        def on_validation_epoch_start(self, trainer, pl_module) -> None:
            self.average = {k: v.clone() for k, v in pl_module.state_dict().items()}

        def on_validation_epoch_end(self, trainer, pl_module) -> None:  # swapped back: live
            self.pairs.append((self.average, {k: v.clone() for k, v in pl_module.state_dict().items()}))

    cfg = _smoke(tmp_path, "train.max_steps=8", "train.ema_start=100", "train.ckpt_every=8",
                 "train.val_every=4", "eval.enabled=false", "eval.final_episodes=0")
    seen = Seen()
    train(cfg, extra_callbacks=[seen])
    from vdiff.training.train import run_dir

    ckpt = load_checkpoint_dict(run_dir(cfg) / "checkpoints" / "step00000008.ckpt")
    assert int(ckpt["averaging_state"]["n_averaged"]) == 0  # before ema_start: no update
    live = ckpt["current_model_state"]
    weights = [k for k in live if k.startswith("model.") and k.endswith(".weight")]
    assert len(weights) > 10
    assert all(torch.equal(ckpt["state_dict"][k], live[k]) for k in weights)
    assert len(seen.pairs) == 2  # steps 4 and 8
    first, second = seen.pairs
    assert all(torch.equal(avg[k], cur[k]) for avg, cur in seen.pairs for k in weights)
    assert max((first[1][k] - second[1][k]).abs().max().item() for k in weights) > 1e-4  # trained
    loaded = load_planner(run_dir(cfg) / "checkpoints" / "step00000008.ckpt").state_dict()
    assert all(torch.equal(loaded[k], live[k]) for k in weights)


def test_checkpoints_never_averaged_plan_with_their_live_weights():
    """A checkpoint written before the EMA followed the live weights holds the untrained
    initial weights as state_dict when it was never averaged: planning takes the live ones."""
    from vdiff.checkpoints import planning_weights

    ema, live = {"w": torch.zeros(2)}, {"w": torch.ones(2)}
    old = {"state_dict": ema, "current_model_state": live,
           "averaging_state": {"n_averaged": torch.tensor(0)}}
    assert planning_weights(old) is live
    averaged = {**old, "averaging_state": {"n_averaged": torch.tensor(3)}}
    assert planning_weights(averaged) is ema
    assert planning_weights({"state_dict": ema}) is ema  # no EMA: the one state there is


def test_training_lowers_the_loss(tmp_path, data_dir):
    """A small model on the small dataset: the loss after training is well below the start."""
    cfg = _smoke(tmp_path, "param=x0", "train.max_steps=200", "train.val_every=1000",
                 "eval.enabled=false", "eval.final_episodes=0")
    from vdiff.training.train import run_dir

    train(cfg)
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    acc = EventAccumulator(str(run_dir(cfg) / "tensorboard"))
    acc.Reload()
    losses = [e.value for e in acc.Scalars("train/loss")]
    assert len(losses) >= 15
    first, last = sum(losses[:2]) / 2, sum(losses[-5:]) / 5
    assert last < 0.8 * first, (first, last)


def test_accumulated_batches_make_one_step_and_schedules_count_steps(tmp_path, data_dir, capsys):
    """train.accumulate_grad_batches=2 (Diffuser's maze2d recipe): each optimizer step adds
    up two batches, and the validation, checkpoint and progress bar counts stay in optimizer
    steps."""

    class Count(L.Callback):
        def __init__(self) -> None:
            self.batches, self.saved_at = 0, []

        def on_train_batch_end(self, trainer, *args) -> None:
            self.batches += 1

        def on_save_checkpoint(self, trainer, *args) -> None:
            self.saved_at.append(trainer.global_step)

    cfg = _smoke(tmp_path, "train.accumulate_grad_batches=2", "train.max_steps=20",
                 "train.val_every=10", "train.ckpt_every=10", "eval.episodes=2",
                 "eval.final_episodes=0", "train.progress=true")
    count = Count()
    capsys.readouterr()
    metrics = train(cfg, extra_callbacks=[count])
    printed = capsys.readouterr()  # Lightning's bars write to stdout
    bar = (printed.out + printed.err).replace("\r", "\n").splitlines()
    assert any(line.startswith("train steps: 100%") and "20/20" in line for line in bar), bar[-5:]
    # not batches (x/40), no epochs (x/-2); only the bars' own lines, since log lines carry
    # temporary paths such as pytest-40/
    bars = [line for line in bar if "%|" in line]
    assert bars and not any(re.search(r"\d/(40|-2)\b", line) for line in bars), bars[-5:]
    run = Path(metrics["run_dir"])
    assert metrics["global_step"] == 20
    assert count.batches == 40
    history = [json.loads(line) for line in (run / "eval_history.jsonl").read_text().splitlines()]
    assert [h["step"] for h in history] == [10, 20]
    # every 10 optimizer steps (ModelCheckpoint's last.ckpt rides on the same saves), then the final
    assert sorted(set(count.saved_at)) == [10, 20]


def test_non_finite_loss_stops_with_step_and_keeps_checkpoint(tmp_path, data_dir, monkeypatch):
    from vdiff.training import system as system_mod

    cfg = _smoke(tmp_path, "train.max_steps=50", "eval.enabled=false", "eval.final_episodes=0")
    original = system_mod.DiffuserSystem._loss

    def poisoned(self, batch):
        loss, info = original(self, batch)
        if self.training and self.global_step >= 25:
            loss = loss * float("nan")
        return loss, info

    monkeypatch.setattr(system_mod.DiffuserSystem, "_loss", poisoned)
    with pytest.raises(NonFiniteLossError, match="step 25"):
        train(cfg)
    from vdiff.training.train import run_dir

    last = load_checkpoint_dict(run_dir(cfg) / "checkpoints" / "last.ckpt")
    assert last["global_step"] == 20  # the last good checkpoint (ckpt_every=20)
    assert all(torch.isfinite(v).all() for v in last["state_dict"].values() if v.is_floating_point())


def test_resume_refuses_changed_settings_and_continues_from_the_newest_step(tmp_path, data_dir):
    """A resumed run may train longer, elsewhere, faster or be evaluated otherwise; a changed
    model or optimizer is another run with its own folder, and a folder whose stored config
    is not the model asked for is refused before anything is written. Resume takes the checkpoint
    of the furthest step, whatever last.ckpt holds, and the eval history has one row a step."""
    from vdiff.config import ConfigError
    from vdiff.training.train import newest_checkpoint, run_dir

    base = ("train.max_steps=20", "train.ckpt_every=10", "train.val_every=10",
            "eval.episodes=1", "eval.final_episodes=0", "eval.figure=false")
    cfg = _smoke(tmp_path, *base)
    train(cfg)
    out = run_dir(cfg)
    stored = (out / "config.yaml").read_text()
    for changed in ("train.lr=0.123", "model.dim=16"):  # another model: another folder
        assert run_dir(_smoke(tmp_path, *base, "resume=true", changed)) != out
    # a folder whose stored config is not the model asked for (copied, edited) is refused
    import re

    edited = re.sub(r"(?m)^(\s+lr: ).*$", r"\g<1>0.123", stored, count=1)
    assert edited != stored
    (out / "config.yaml").write_text(edited)
    with pytest.raises(ConfigError, match="train.lr"):
        train(_smoke(tmp_path, *base, "resume=true"))
    assert (out / "config.yaml").read_text() == edited  # refused before any write
    (out / "config.yaml").write_text(stored)

    ckpts = out / "checkpoints"
    stale = load_checkpoint_dict(ckpts / "last.ckpt")  # last.ckpt says step 10, as in a
    stale["global_step"] = 10  # folder copied over an older run's
    torch.save(stale, ckpts / "last.ckpt")
    (ckpts / "x.ckpt.tmp").write_bytes(b"half a write")
    assert newest_checkpoint(ckpts).name == "step00000020.ckpt"
    train(_smoke(tmp_path, *base, "resume=true", "train.max_steps=30", "eval.episodes=2"))
    assert load_checkpoint_dict(ckpts / "last.ckpt")["global_step"] == 30
    assert not list(ckpts.glob("*.tmp")) and not list(ckpts.glob("last-v*.ckpt"))
    steps = [json.loads(line)["step"] for line in (out / "eval_history.jsonl").read_text().splitlines()]
    assert steps == [10.0, 20.0, 30.0]


def test_training_watches_the_also_planners_each_in_its_own_curve(tmp_path, data_dir):
    """eval.also evaluates more presets at every validation: one eval_history line per
    (step, planner) and TensorBoard scalars under eval/<preset>/."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    cfg = _smoke(tmp_path, "train.max_steps=10", "train.val_every=5", "eval.episodes=1",
                 "eval.final_episodes=0", "eval.figure=false", "eval.also=[mppi]",
                 "eval.also_episodes=1", "eval.planner.k=1")
    out = Path(train(cfg)["run_dir"])
    rows = [json.loads(line) for line in (out / "eval_history.jsonl").read_text().splitlines()]
    assert [(r["step"], r["planner"]) for r in rows] == [
        (5.0, "open_loop"), (5.0, "mppi"), (10.0, "open_loop"), (10.0, "mppi")]
    assert {r["knowledge"] for r in rows if r["planner"] == "mppi"} == {"dynamics+map"}
    events = EventAccumulator(str(out / "tensorboard"))
    events.Reload()
    steps = [e.step for e in events.Scalars("eval/score")]
    assert len(steps) == 2 and [e.step for e in events.Scalars("eval/mppi/score")] == steps


def test_an_unknown_also_preset_is_refused_at_config_time():
    from vdiff.config import ConfigError

    with pytest.raises(ConfigError, match="eval.also: unknown planner preset 'nope'"):
        load_config(["budget=smoke", "eval.also=[nope]"])


def test_a_resume_past_an_unloadable_checkpoint_says_which_it_resumes_from(tmp_path, caplog):
    import logging

    from vdiff.training.train import newest_checkpoint

    older = tmp_path / "step00000010.ckpt"
    torch.save({"global_step": 10}, older)
    (tmp_path / "last.ckpt").write_bytes(b"half a checkpoint")  # a copy cut short, say
    with caplog.at_level(logging.WARNING, logger="vdiff.train"):
        assert newest_checkpoint(tmp_path) == older
    (said,) = [r.getMessage() for r in caplog.records]
    assert said.startswith(
        f"resume=true: resuming from {older} (step 10), the newest checkpoint that loads: "
        f"{tmp_path / 'last.ckpt'}: not a loadable vdiff checkpoint (truncated, or not a "
        "PyTorch checkpoint: "), said
    older.unlink()  # none loads: refused, not a new run over the folder
    with pytest.raises(ValueError, match=f"resume=true: no checkpoint of {tmp_path} can be loaded "
                                         rf"\({tmp_path / 'last.ckpt'}: not a loadable"):
        newest_checkpoint(tmp_path)
