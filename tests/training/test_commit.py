import subprocess

from vdiff.provenance import git_commit


def _git(cwd, *args):
    subprocess.run(["git", *args], cwd=cwd, check=True, capture_output=True,
                   env={"GIT_AUTHOR_NAME": "t", "GIT_AUTHOR_EMAIL": "t@t", "GIT_COMMITTER_NAME": "t",
                        "GIT_COMMITTER_EMAIL": "t@t", "HOME": str(cwd)})


def test_a_process_keeps_naming_the_commit_it_started_with(tmp_path):
    _git(tmp_path, "init", "-q")
    (tmp_path / "a.txt").write_text("1")
    _git(tmp_path, "add", "a.txt")
    _git(tmp_path, "commit", "-qm", "one")
    first = git_commit(tmp_path)
    assert len(first) == 40 and not first.endswith("+dirty")
    (tmp_path / "a.txt").write_text("2")
    _git(tmp_path, "commit", "-qam", "two")  # someone commits while a long run trains
    assert git_commit(tmp_path) == first
    assert git_commit(tmp_path / "nowhere") == "unknown"


def test_every_command_pins_the_commit_before_its_work():
    # a record written after an edit to the tree must still name the code the command ran
    from vdiff.cli import main

    git_commit.cache_clear()
    assert main(["eval", "nowhere.safetensors", "eval.planner.k=0"]) != 0  # fails before any work
    assert git_commit.cache_info().currsize == 1
