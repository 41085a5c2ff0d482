"""A kill -9 of `vdiff reproduce-table` mid-training, then the same command (apart from
test_reproduce.py, so that a parallel run spreads the two longest tests)."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest


@pytest.mark.slow
def test_kill_9_of_the_table_mid_training_then_the_same_command_finishes_the_cell(tmp_path):
    """A killed reproduce-table leaves no record, no release and nothing half-written; the
    same command resumes the cell's training from its newest checkpoint and records it."""
    import signal
    import time

    from vdiff.checkpoints import load_checkpoint_dict

    dirs = ["--run-dir", str(tmp_path / "runs"), "--records-dir", str(tmp_path / "records"),
            "--releases-dir", str(tmp_path / "releases"), "--out-dir", str(tmp_path / "out")]
    command = [sys.executable, "-m", "vdiff.cli", "reproduce-table", "--budget", "smoke",
               "--mazes", "umaze", "--columns", "vd", "--seeds", "1", "--quiet", *dirs,
               "train.max_steps=160", "train.ckpt_every=20", "eval.enabled=false",
               "eval.final_episodes=2", "data.generate_steps=5000", "train.num_threads=1"]
    env = {**os.environ, "VDIFF_DATA_DIR": str(tmp_path / "data"), "OMP_NUM_THREADS": "1"}
    proc = subprocess.Popen(command, env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline, killed_at = time.time() + 300, None
    while time.time() < deadline and proc.poll() is None:
        last = next((tmp_path / "runs").glob("umaze/*/seed0/checkpoints/last.ckpt"), None)
        if last is not None and load_checkpoint_dict(last)["global_step"] >= 40:
            killed_at = load_checkpoint_dict(last)["global_step"]
            break
        time.sleep(0.3)
    assert proc.poll() is None and killed_at is not None, "the training ended before the kill"
    os.kill(proc.pid, signal.SIGKILL)
    proc.wait()
    record = tmp_path / "records" / "smoke" / "umaze" / "vd" / "seed0.json"
    assert not record.exists() and not (tmp_path / "releases").exists()
    again = subprocess.run(command, env=env, capture_output=True, text=True, timeout=600)
    assert again.returncode == 0, again.stderr[-2000:]
    data = json.loads(record.read_text())
    assert data["checkpoint_step"] == 160 and len(data["returns"]) == 2
    assert (tmp_path / "releases" / "smoke" / "umaze" / "vd" / "seed0.safetensors").is_file()
    assert not [p for p in tmp_path.rglob("*") if p.name.endswith((".tmp", ".partial"))]
