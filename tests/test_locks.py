"""One writer per run folder: the lock a live process holds says "busy", a killed one's never."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from vdiff.errors import RunBusyError
from vdiff.locks import LOCK_NAME, LockHeld, held_elsewhere, writer_elsewhere, writer_lock

ROOT = Path(__file__).resolve().parents[1]


def _holder(folder: Path) -> subprocess.Popen:
    code = ("import sys, time\nfrom vdiff.locks import writer_lock\n"
            f"with writer_lock({str(folder)!r}):\n    print('up', flush=True)\n    time.sleep(120)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline() == "up\n"
    return proc


def test_a_live_writer_is_busy_and_a_killed_one_is_not(tmp_path):
    folder = tmp_path / "runs" / "umaze" / "run" / "seed0"
    assert not writer_elsewhere(folder)  # no folder, no writer
    proc = _holder(folder)
    try:
        assert writer_elsewhere(folder)
        with pytest.raises(RunBusyError, match="another process is writing this run"), \
                writer_lock(folder):
            pass
    finally:
        proc.kill()  # kill -9: no cleanup ran, the lock file stays behind
        proc.wait()
    assert (folder / LOCK_NAME).is_file() and not writer_elsewhere(folder)
    with writer_lock(folder):
        (folder / "config.yaml").write_text("x")
    assert (folder / "config.yaml").is_file()  # a folder with content stays


def test_a_refused_run_leaves_no_folder(tmp_path):
    folder = tmp_path / "runs" / "umaze" / "run" / "seed0"
    with pytest.raises(ValueError), writer_lock(folder):
        raise ValueError("refused before writing anything")
    assert list(tmp_path.iterdir()) == []  # the folder and the parents made for it are gone


def test_train_refuses_a_run_another_process_is_writing(tmp_path):
    from vdiff.config import load_config
    from vdiff.training.train import run_dir, train

    cfg = load_config(["budget=smoke", f"run_dir={tmp_path / 'runs'}"])
    proc = _holder(run_dir(cfg))
    try:
        with pytest.raises(RunBusyError, match=str(run_dir(cfg))):
            train(cfg)  # refused before any file is read or written
    finally:
        proc.kill()
        proc.wait()
    assert sorted(p.name for p in run_dir(cfg).iterdir()) == [LOCK_NAME]


def test_an_exclusive_lock_waits_for_the_process_that_holds_it(tmp_path):
    """A cell's record (and a sweep's model) is made by one process at a time: the second
    waits until the first lets go, then gets the lock."""
    from vdiff.locks import exclusive

    path, done = tmp_path / "cell" / "seed0.lock", tmp_path / "holder-done"
    # the holder writes its marker as the last thing it does while holding the lock
    code = ("import time\nfrom pathlib import Path\nfrom vdiff.locks import exclusive\n"
            f"with exclusive({str(path)!r}):\n    print('up', flush=True)\n    time.sleep(1)\n"
            f"    Path({str(done)!r}).write_text('x')\n")
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, text=True,
                            cwd=Path(__file__).resolve().parents[1])
    try:
        assert proc.stdout.readline() == "up\n"
        assert not done.exists()
        with pytest.raises(LockHeld, match="seed0.lock"), exclusive(path, wait=False):
            pass  # not waiting: refused at once while the holder has it
        assert held_elsewhere(path) and not held_elsewhere(tmp_path / "no.lock")
        with exclusive(path):
            assert done.exists()  # it got the lock only after the holder's block ended
    finally:
        proc.kill()
        proc.wait()
    assert path.is_file() and not held_elsewhere(path)  # its file stays, nobody holds it
