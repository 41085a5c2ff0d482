"""Training as separate processes: a kill -9 mid-run then resume, and Lightning DDP on two
CPU processes (apart from test_train.py, so that a parallel run spreads them)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pytest

from vdiff.checkpoints import load_checkpoint_dict
from vdiff.config import load_config
from vdiff.planning.bundle import load_planner


@pytest.mark.slow
def test_resume_after_kill_9_loses_at_most_one_checkpoint_interval(tmp_path, data_dir):
    args = ["budget=smoke", f"run_dir={tmp_path / 'runs'}", "train.max_steps=400",
            "train.ckpt_every=20", "eval.enabled=false", "eval.final_episodes=0",
            "train.progress=false"]
    env = {**os.environ, "VDIFF_DATA_DIR": str(data_dir), "OMP_NUM_THREADS": "1"}
    cfg = load_config(args)
    from vdiff.training.train import run_dir

    last = run_dir(cfg) / "checkpoints" / "last.ckpt"
    proc = subprocess.Popen([sys.executable, "-m", "vdiff.cli", "train", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.time() + 240
    step_at_kill = 0
    while time.time() < deadline and proc.poll() is None:
        if last.exists():
            step_at_kill = load_checkpoint_dict(last)["global_step"]
            if step_at_kill >= 40:
                break
        time.sleep(0.5)
    assert proc.poll() is None, "training finished before it could be killed"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    assert step_at_kill >= 40
    killed_at = load_checkpoint_dict(last)["global_step"]

    resumed = subprocess.run([sys.executable, "-m", "vdiff.cli", "train", *args, "resume=true",
                              "train.max_steps=" + str(killed_at + 40)],
                             env=env, capture_output=True, text=True, timeout=300)
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    assert "Restoring states from the checkpoint path" in resumed.stderr
    final = load_checkpoint_dict(last)
    assert final["global_step"] == killed_at + 40


@pytest.mark.slow
def test_ddp_on_two_cpu_processes_writes_one_run(tmp_path, data_dir):
    """Lightning DDP (gloo, two processes on the CPU) as a user starts it: one command, rank 1
    launched by Lightning. One set of checkpoints, one eval_history line per validation, one
    final evaluation, all from rank 0; the checkpoint plans."""
    args = ["budget=smoke", f"run_dir={tmp_path / 'runs'}", "train.strategy=ddp",
            "train.devices=2", "train.accelerator=cpu", "train.max_steps=20",
            "train.val_every=10", "train.ckpt_every=10", "eval.episodes=2",
            "eval.final_episodes=2", "train.progress=false", "train.num_threads=1",
            "train.ema_start=5", "train.ema_every=1"]
    env = {**os.environ, "VDIFF_DATA_DIR": str(data_dir), "OMP_NUM_THREADS": "1"}
    proc = subprocess.run([sys.executable, "-m", "vdiff.cli", "train", *args], env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "distributed_backend=gloo" in proc.stderr and "MEMBER: 2/2" in proc.stderr
    from vdiff.training.train import run_dir

    run = run_dir(load_config(args))
    assert sorted(p.name for p in (run / "checkpoints").iterdir()) == ["last.ckpt",
                                                                       "step00000020.ckpt"]
    history = [json.loads(line) for line in (run / "eval_history.jsonl").read_text().splitlines()]
    assert [h["step"] for h in history] == [10, 20]  # rank 1 evaluates and writes nothing
    assert json.loads((run / "eval.json").read_text())["episodes"] == 2
    planner = load_planner(run / "checkpoints" / "last.ckpt")
    assert planner.meta["global_step"] == 20 and planner.cfg.train.strategy == "ddp"
    # one EMA, updated after each of the steps 5..19 of 0..19 (the ranks agree, so do their averages)
    ckpt = load_checkpoint_dict(run / "checkpoints" / "last.ckpt")
    assert int(ckpt["averaging_state"]["n_averaged"]) == 15
    ema, live = ckpt["state_dict"], ckpt["current_model_state"]
    assert ema.keys() == live.keys() and any(not ema[k].equal(live[k]) for k in ema)
