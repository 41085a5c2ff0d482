"""A file written through vdiff.atomic is complete or absent, whatever happens mid-write."""

import pytest

from vdiff.atomic import atomic_path, remove_leftovers, temporary_name, write_text_atomic


def test_a_failed_write_keeps_the_old_file_and_leaves_nothing(tmp_path):
    path = tmp_path / "sub" / "record.json"
    write_text_atomic(path, "old")
    with pytest.raises(RuntimeError), atomic_path(path) as tmp:
        tmp.write_text("half a wri")
        raise RuntimeError("killed")
    assert path.read_text() == "old"
    assert sorted(p.name for p in path.parent.iterdir()) == ["record.json"]
    write_text_atomic(path, "new")
    assert path.read_text() == "new" and not temporary_name(path).exists()


def test_leftovers_of_a_killed_writer_are_removed_and_nothing_else(tmp_path):
    keep = [tmp_path / "last.ckpt", tmp_path / "eval.json"]
    stale = [temporary_name(tmp_path / "last.ckpt"), tmp_path / "step00000500.ckpt.tmp"]
    for p in keep + stale:
        p.write_text("x")
    assert remove_leftovers(tmp_path) == sorted(stale)
    assert sorted(tmp_path.iterdir()) == sorted(keep)
    assert remove_leftovers(tmp_path / "missing") == []


def test_a_killed_writers_temporary_is_removed_by_the_next_write(tmp_path):
    import subprocess
    import sys

    from vdiff.atomic import temporary_name, write_text_atomic

    target = tmp_path / "record.json"
    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()  # a pid that no longer runs
    left = target.with_name(f".{target.name}.{dead.pid}.tmp")
    left.write_text("half a reco")
    alive = target.with_name(f".{target.name}.1.tmp")  # pid 1 always runs: a live writer's
    alive.write_text("in progress")
    other = tmp_path / f".other.json.{dead.pid}.tmp"  # another target's: left to its writer
    other.write_text("x")
    write_text_atomic(target, "{}")
    assert target.read_text() == "{}" and not left.exists()
    assert alive.exists() and other.exists() and not temporary_name(target).exists()
