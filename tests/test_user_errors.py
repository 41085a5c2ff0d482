"""A user's mistake is one line on stderr and exit code 2, never a traceback, and it is
caught before any work (nothing trained, generated or written)."""

from __future__ import annotations

from pathlib import Path

import pytest

from vdiff.cli import main
from vdiff.config import load_config


def _one_line_error(capsys, argv: list[str], command=main, prog: str = "vdiff") -> str:
    rc = command(argv)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(f"{prog}: error: "), err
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


@pytest.mark.parametrize("argv, key", [
    (["train", "budget=gpu"], "train.accelerator"),
    (["baseline", "cql", "umaze", "budget=gpu"], "train.device"),
    (["train", "budget=smoke", "train.accelerator=cuda"], "train.accelerator"),
])
def test_a_cuda_run_without_a_gpu_is_one_line_before_any_work(capsys, tmp_path, argv, key):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is there")
    err = _one_line_error(capsys, [*argv, f"run_dir={tmp_path / 'runs'}"])
    assert f"{key}: " in err and "needs a CUDA GPU" in err
    assert not (tmp_path / "runs").exists()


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
    # refused for the output, before the checkpoint is even read
    assert err.startswith(f"vdiff: error: out {path.split('/x.json')[0]}") and "missing" not in err


def test_eval_num_envs_zero_is_refused(capsys, tmp_path):
    err = _one_line_error(capsys, ["eval", str(tmp_path / "x.ckpt"), "--num-envs", "0"])
    assert "num_envs: must be >= 1" in err


@pytest.mark.parametrize("out", ["{file}/x.hdf5", "{dir}"])
def test_data_generate_output_is_checked_before_generating(capsys, a_file, tmp_path, out):
    err = _one_line_error(capsys, ["data", "generate", "umaze", "--steps", "100000",
                                   "--out", out.format(file=a_file, dir=tmp_path)])
    assert "data.path" in err


@pytest.mark.parametrize("words,named", [(["umaze", "train.lr=1"], "train.lr"),
                                         (["umaze", "data.seed=x"], "data.seed"),
                                         (["umaze", "medium"], "one maze"), (["maze=nowhere"], "maze"),
                                         (["umaze", "mazefoo=1"], "mazefoo: not a dataset setting")])
def test_data_generate_takes_the_dataset_settings_of_a_run_only(capsys, words, named):
    assert named in _one_line_error(capsys, ["data", "generate", *words])


def test_data_generate_key_value_makes_the_dataset_train_would_use(tmp_path, monkeypatch):
    """``vdiff data generate maze=M budget=B data.seed=S`` writes what ``vdiff train`` with
    the same words generates; the flags are the same settings."""
    import h5py

    from vdiff.cli import main

    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path / "data"))
    assert main(["data", "generate", "maze=umaze", "budget=smoke", "data.seed=3", "--quiet"]) == 0
    made = list((tmp_path / "data").glob("*.hdf5"))
    from vdiff.config import load_config
    from vdiff.training.train import dataset_path

    assert made == [dataset_path(load_config(["budget=smoke", "data.seed=3"]))]  # found, not remade
    flags = tmp_path / "flags.hdf5"
    assert main(["data", "generate", "umaze", "--steps", "20000", "--seed", "3", "--out", str(flags),
                 "--quiet"]) == 0
    with h5py.File(made[0]) as a, h5py.File(flags) as b:
        assert a["observations"].shape == (20000, 4)
        assert (a["observations"][:] == b["observations"][:]).all()


def _tiny_checkpoint(path: Path, *described: str, built: bool = False) -> Path:
    """An untrained smoke system saved as a checkpoint whose config says ``described``
    (``built``: the system is built from that config, so its weights fit it)."""
    from vdiff.config import load_config

    return _checkpoint_of(load_config(["budget=smoke", *(described if built else ())]), path,
                          load_config(["budget=smoke", *described]))


def _checkpoint_of(cfg, path: Path, described=None) -> Path:
    """An untrained system of the run config ``cfg`` saved as a checkpoint whose config
    says ``described`` (default: ``cfg``)."""
    import torch

    from vdiff.config import config_to_dict
    from vdiff.data.normalizers import LimitsNormalizer
    from vdiff.training.system import DiffuserSystem

    norm = LimitsNormalizer(6).fit(torch.stack([torch.zeros(6), torch.ones(6)]))
    system = DiffuserSystem(config_to_dict(cfg), 2, 4, norm)
    meta = {"config": config_to_dict(described or cfg), "action_dim": 2, "obs_dim": 4,
            "normalizer": cfg.data.normalizer}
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
    assert "start 100,100: not a free position of maze2d-umaze-v1" in err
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
    assert not (tmp_path / "runs").exists()  # refused before its run folder was made


def test_an_unreadable_dataset_leaves_no_run_folder(capsys, tmp_path):
    bad = tmp_path / "bad.hdf5"
    bad.write_text("not HDF5\n")
    err = _one_line_error(capsys, ["train", "budget=smoke", f"data.path={bad}",
                                   f"run_dir={tmp_path / 'runs' / 'deeper'}"])
    assert f"{bad}: not a readable HDF5 file" in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad.hdf5"]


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


@pytest.fixture
def bad_checkpoint(request, tmp_path: Path) -> tuple[Path, str]:
    """A checkpoint path that is missing, or a text file: (path, what the error says)."""
    if request.param == "missing":
        return tmp_path / "missing.ckpt", "no such"
    path = tmp_path / "notes.ckpt"
    path.write_text("not a checkpoint\n")
    return path, "not a"  # not a loadable vdiff checkpoint / not a safetensors file


def _script(path: str):
    import importlib.util

    root = Path(__file__).resolve().parents[1]
    spec = importlib.util.spec_from_file_location(f"_script_{Path(path).stem}", root / path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _compare(bad: str, tmp: Path) -> int:
    from vdiff.cli import main

    return main(["compare", bad, "episodes=1", f"out={tmp / 'cmp'}"])


BAD_CHECKPOINT_COMMANDS = {
    "compare": ("vdiff", _compare),
    "bench_eval": ("", lambda bad, tmp: _script("benchmarks/bench_eval.py").main(
        ["--checkpoint", bad, "--quick", "--threads", "1", "--json", str(tmp / "b.json")])),
    "plan_arrival": ("", lambda bad, tmp: _script("benchmarks/plan_arrival.py").main(
        [bad, "--episodes", "1"])),
    "learned_scorer_agreement": ("", lambda bad, tmp: _script(
        "benchmarks/learned_scorer_agreement.py").main([bad, "--episodes", "1"])),
}


@pytest.mark.parametrize("bad_checkpoint", ["missing", "text"], indirect=True)
@pytest.mark.parametrize("command", sorted(BAD_CHECKPOINT_COMMANDS))
def test_a_bad_checkpoint_is_one_line_in_every_script(capsys, tmp_path, bad_checkpoint, command):
    prog, run = BAD_CHECKPOINT_COMMANDS[command]
    path, says = bad_checkpoint
    rc = run(str(path), tmp_path)
    err = capsys.readouterr().err.strip()
    assert rc == 2, err
    assert len(err.splitlines()) == 1 and "Traceback" not in err, err
    assert err.startswith(prog) and ": error: " in err, err
    assert f"{path}: {says}" in err, err
    assert [p.name for p in tmp_path.iterdir()] == ([path.name] if path.exists() else [])


def test_checkpoints_of_two_mazes_are_not_pooled_as_seeds(capsys, tmp_path, monkeypatch):
    import vdiff.evaluation.report as report

    umaze = _tiny_checkpoint(tmp_path / "umaze.ckpt")
    medium = _tiny_checkpoint(tmp_path / "medium.ckpt", "maze=medium", built=True)

    def no_episodes(*args, **kwargs):
        raise AssertionError("evaluated before the checkpoints were compared")

    monkeypatch.setattr(report, "evaluate_planner", no_episodes)
    err = _one_line_error(capsys, ["eval", str(umaze), str(medium), "--episodes", "1"])
    assert f"{umaze} is a umaze model and {medium} a medium one" in err
    assert "only training seeds of one model are pooled" in err


def test_seeds_of_one_model_pool_and_other_configs_are_named(tmp_path):
    from vdiff.config import ConfigError
    from vdiff.evaluation.report import one_model
    from vdiff.planning.bundle import load_planner

    def system(name: str, *described: str):
        path = _tiny_checkpoint(tmp_path / f"{name}.ckpt", *described, built=True)
        return path, load_planner(path)

    seed0, seed1 = system("seed0"), system("seed1", "seed=1")
    wider = system("wider", "seed=1", "model.dim=16")
    assert one_model([seed0, seed1]) == one_model([seed0])  # two seeds of one model
    with pytest.raises(ConfigError, match=r"wider.ckpt are not training seeds of one model "
                                          r"\(their training configs differ in model\.dim\)"):
        one_model([seed0, seed1, wider])


def test_data_generate_removes_a_killed_runs_partial_file_first(tmp_path, monkeypatch):
    import os
    import subprocess

    from vdiff.data import generate
    from vdiff.data.io import partial_path

    out = tmp_path / "maze2d-umaze-v1.hdf5"
    killed = subprocess.Popen(["true"])
    killed.wait()  # its pid names a writer that no longer runs
    stale = partial_path(out, killed.pid)
    stale.write_bytes(b"half an HDF5 file")
    running = partial_path(out, os.getppid())  # a writer that still runs keeps its file
    running.write_bytes(b"being written")
    other = partial_path(tmp_path / "maze2d-medium-v1.hdf5", killed.pid)  # another output's
    other.write_bytes(b"")

    class Rollout(Exception):
        pass

    def rollout(*args, **kwargs):  # the long part: what is in the folder when it starts
        raise Rollout(sorted(p.name for p in tmp_path.iterdir()))

    monkeypatch.setattr(generate, "rollout_stream", rollout)
    with pytest.raises(Rollout) as seen:
        main(["data", "generate", "umaze", "--steps", "2000", "--out", str(out), "--quiet"])
    assert seen.value.args[0] == sorted([running.name, other.name])


def _tiny_release(folder: Path, rel: str = "smoke/umaze/vd/seed0.safetensors",
                  index: bool = True) -> Path:
    """``_tiny_checkpoint`` released to ``folder/rel``, listed (``index``) in ``folder``'s
    release index as the table's releases are."""
    from vdiff.release import release_checkpoint, write_index

    folder.mkdir(parents=True, exist_ok=True)
    ckpt = _tiny_checkpoint(folder / "tiny.ckpt", built=True)
    out = folder / rel
    release_checkpoint(ckpt, out)
    ckpt.unlink()
    if index:
        write_index(folder)
    return out


def _bad_release(kind: str, tmp_path: Path) -> tuple[Path, str]:
    """A ``.safetensors`` file that is not a release: (path, what its one line says)."""
    path = tmp_path / "bad" / "seed0.safetensors"
    path.parent.mkdir()
    if kind == "random":
        path.write_bytes(bytes(range(256)) * 8)
        return path, "not a readable safetensors file (truncated, or another kind of file: "
    if kind == "truncated":
        whole = _tiny_release(tmp_path / "made", index=False).read_bytes()
        path.write_bytes(whole[: len(whole) // 2])
        return path, "not a readable safetensors file (truncated, or another kind of file: "
    _tiny_checkpoint(path)  # a training checkpoint renamed
    return path, "not a readable safetensors file (a PyTorch checkpoint under a release's name: "


RELEASE_COMMANDS = {
    "eval": lambda bad, tmp: ["eval", bad, "--episodes", "1"],
    "plan": lambda bad, tmp: ["plan", bad, "--start", "1,1", "--goal", "3,1",
                              "--out", str(tmp / "out" / "plan.png")],
    "release": lambda bad, tmp: ["release", bad, str(tmp / "out" / "again.safetensors")],
    "compare": lambda bad, tmp: ["compare", bad, "episodes=1", f"out={tmp / 'out'}"],
}


@pytest.mark.parametrize("kind", ["random", "truncated", "checkpoint"])
@pytest.mark.parametrize("command", sorted(RELEASE_COMMANDS))
def test_a_bad_release_is_one_line_in_every_command(capsys, tmp_path, kind, command):
    path, says = _bad_release(kind, tmp_path)
    err = _one_line_error(capsys, RELEASE_COMMANDS[command](str(path), tmp_path))
    assert f"{path}: {says}" in err
    assert not (tmp_path / "out").exists()  # nothing written before the file was read


@pytest.mark.parametrize("command", sorted(RELEASE_COMMANDS))
def test_a_release_whose_sha256_disagrees_with_its_index_is_refused(capsys, tmp_path, command):
    """The index is found from the file's own folder: no flag names it."""
    from vdiff.release import sha256

    path = _tiny_release(tmp_path / "releases")
    listed = sha256(path)
    raw = bytearray(path.read_bytes())
    raw[-1] ^= 1  # one bit of one weight
    path.write_bytes(bytes(raw))
    err = _one_line_error(capsys, RELEASE_COMMANDS[command](str(path), tmp_path))
    assert (f"{path}: its sha256 {sha256(path)[:12]}... is not the {listed[:12]}... "
            f"{tmp_path / 'releases' / 'README.md'} lists for it") in err
    assert not (tmp_path / "out").exists()


def test_an_indexed_release_as_released_loads_and_an_unindexed_one_too(tmp_path):
    from vdiff.checkpoints import indexed_sha256
    from vdiff.planning.bundle import load_planner
    from vdiff.release import sha256

    path = _tiny_release(tmp_path / "releases")
    assert indexed_sha256(path) == (tmp_path / "releases" / "README.md", sha256(path))
    assert load_planner(path).meta["global_step"] == 1
    loose = _tiny_release(tmp_path / "loose", index=False)  # not released into an index yet
    assert indexed_sha256(loose) is None and load_planner(loose).meta["global_step"] == 1


@pytest.mark.parametrize("make", ["random", "plain pickle", "release"])
def test_an_unloadable_checkpoint_never_repeats_torchs_advice(capsys, tmp_path, make):
    import pickle

    path = tmp_path / "model.ckpt"
    if make == "random":
        path.write_bytes(bytes(range(256)) * 8)
    elif make == "plain pickle":
        path.write_bytes(pickle.dumps({"state_dict": {}}, protocol=4))
    else:
        path.write_bytes(_tiny_release(tmp_path / "made", index=False).read_bytes())
    err = _one_line_error(capsys, ["eval", str(path), "--episodes", "1"])  # torch's warning too
    assert "weights_only" not in err and "trusted source" not in err
    assert err.startswith(f"vdiff: error: {path}: " + (
        "a release (safetensors) under a checkpoint's name" if make == "release"
        else "not a loadable vdiff checkpoint (truncated, or not a PyTorch checkpoint: "
             "UnpicklingError: Unsupported operand "))


@pytest.mark.parametrize("folder", ["missing", "empty", "repository"])
def test_release_index_of_a_folder_that_is_not_one_of_releases_is_refused(capsys, tmp_path, folder):
    root = tmp_path / "releases"
    if folder == "empty":
        root.mkdir()
    if folder == "repository":  # `--index .` in a checkout: its README is no index
        _tiny_release(root, index=False)
        (root / "README.md").write_text("# vdiff\n\nthe project's page\n")
    err = _one_line_error(capsys, ["release", "--index", str(root)])
    assert err.startswith({"missing": f"vdiff: error: index {root}: no such folder",
                           "empty": f"vdiff: error: index {root}: holds no release (*.safetensors)",
                           "repository": f"vdiff: error: index {root / 'README.md'}: not a "
                                         "release index"}[folder])
    if folder == "missing":
        assert not root.exists()
    if folder == "repository":
        assert (root / "README.md").read_text() == "# vdiff\n\nthe project's page\n"


# --- the table's inputs: records and releases, checked before any work -------------------

def _table_opts(tmp_path: Path):
    from vdiff.reproduce import Options

    return Options(budget="smoke", seeds=1, run_dir=str(tmp_path / "runs"),
                   records_dir=str(tmp_path / "records"), releases_dir=str(tmp_path / "releases"),
                   progress=False)


def _record_of(cell, returns=(190.0, 0.0, 201.0)) -> dict:
    """A whole record of ``cell`` (what ``make_record`` keeps that the table reads)."""
    from vdiff.evaluation.scores import summarize
    from vdiff.reproduce.cells import RECORD_VERSION

    return {"record_version": RECORD_VERSION, "column": cell.column.key, "label": cell.column.label,
            "maze": cell.maze, "seed": cell.seed, "budget": "smoke",
            "config_hash": cell.config_hash, "config": cell.config, "returns": list(returns),
            "privileged": False, "knowledge": "none", **summarize(returns, cell.maze)}


@pytest.fixture
def recorded_vd(tmp_path):
    """VD eta=0's U-Maze seed-0 cell of a smoke table in tmp_path, with its record."""
    import json

    from vdiff.reproduce import resolve_cell
    from vdiff.reproduce.cells import BY_KEY

    cell = resolve_cell(BY_KEY["vd"], "umaze", 0, _table_opts(tmp_path))
    cell.cache.parent.mkdir(parents=True)
    cell.cache.write_text(json.dumps(_record_of(cell)))
    return cell


def _spoil(cell, how: str) -> tuple[Path, str]:
    """The cell's record (or one beside it) made bad in one way: (file, what its line says)."""
    import json

    from vdiff.reproduce.cells import RECORD_VERSION

    record = json.loads(cell.cache.read_text())
    path, text = cell.cache, None
    if how == "truncated":
        text = cell.cache.read_text()[:200]
        says = "not a record (invalid JSON: "
    elif how == "a list":
        text, says = json.dumps([record]), "not a record (a JSON list, not an object)"
    elif how == "summary":
        record["score_mean"] += 0.1
        says = f"its score_mean {record['score_mean']!r} is not that of its own returns"
    elif how == "fewer returns":
        record["returns"] = record["returns"][:-1]
        says = "2 returns for 3 episodes"
    elif how == "no returns":
        del record["returns"]
        says = "not a whole record (no 'returns')"
    elif how == "future version":
        record["record_version"] = RECORD_VERSION + 1
        says = f"record version {RECORD_VERSION + 1} is newer than this checkout's {RECORD_VERSION}"
    elif how == "unknown column":
        path = cell.cache.parents[1] / "vd_retired" / "seed0.json"
        path.parent.mkdir()
        record["column"] = "vd_retired"
        says = "its column 'vd_retired' is not a column of the table"
    else:  # another seed's record put in this one's place
        record["seed"] = 1
        says = "the record of vd umaze 1 smoke, in the place of vd umaze 0 smoke"
    path.write_text(text if text is not None else json.dumps(record))
    return path, says


SPOILED = ["truncated", "a list", "summary", "fewer returns", "no returns", "future version",
           "unknown column", "another seed"]


@pytest.mark.parametrize("how", SPOILED)
def test_a_bad_record_is_named_never_dropped_or_used(recorded_vd, how):
    from vdiff.reproduce.records import cached_record, check_records

    assert cached_record(recorded_vd)["returns"] == [190.0, 0.0, 201.0]  # whole, it is served
    path, says = _spoil(recorded_vd, how)
    with pytest.raises(ValueError) as err:
        check_records([recorded_vd], recorded_vd.cache.parents[3], "smoke")
    assert str(err.value).startswith(f"{path}: {says}"), err.value
    assert len(str(err.value).splitlines()) == 1


def test_table_only_with_a_bad_record_writes_no_table(capsys, tmp_path, recorded_vd):
    path, says = _spoil(recorded_vd, "fewer returns")
    err = _one_line_error(capsys, ["reproduce-table", "table_only=true", "budget=smoke", "seeds=1",
                                   f"records_dir={tmp_path / 'records'}",
                                   f"out_dir={tmp_path / 'out'}"])
    assert f"{path}: {says}" in err and not (tmp_path / "out").exists()


@pytest.mark.parametrize("switch, folder", [("table_only", "records_dir"),
                                            ("from_released", "releases_dir"),
                                            ("from_released", "records_dir")])
def test_a_mistyped_records_or_releases_dir_is_an_error_not_an_empty_table(capsys, tmp_path,
                                                                          switch, folder):
    (tmp_path / "releases").mkdir()
    (tmp_path / "records").mkdir()
    err = _one_line_error(capsys, [
        "reproduce-table", f"{switch}=true", "budget=smoke", "seeds=1", "mazes=umaze",
        "columns=vd", f"records_dir={tmp_path / 'records'}", f"run_dir={tmp_path / 'runs'}",
        f"{folder}={tmp_path / 'relesaes'}", f"out_dir={tmp_path / 'out'}"])
    assert err.startswith(f"vdiff: error: {folder} {tmp_path / 'relesaes'}: no such folder")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["records", "releases"]


@pytest.mark.parametrize("folder", ["records_dir", "releases_dir"])
def test_a_dry_run_says_first_that_a_given_folder_does_not_exist(capsys, tmp_path, folder):
    (tmp_path / "releases").mkdir()
    (tmp_path / "records").mkdir()
    assert main(["reproduce-table", "dry_run=true", "budget=smoke", "seeds=1", "mazes=umaze",
                 "columns=vd", f"records_dir={tmp_path / 'records'}",
                 f"releases_dir={tmp_path / 'releases'}", f"run_dir={tmp_path / 'runs'}",
                 f"{folder}={tmp_path / 'relesaes'}"]) == 0
    first, *plan = capsys.readouterr().out.splitlines()
    assert first.startswith(f"{folder} {tmp_path / 'relesaes'}: no such folder yet"), first
    assert any(line.startswith("vd umaze seed0: to train") for line in plan), plan
    assert sorted(p.name for p in tmp_path.iterdir()) == ["records", "releases"]


def test_table_only_with_overrides_no_record_was_made_with_is_refused(capsys, tmp_path,
                                                                       recorded_vd):
    import json

    argv = ["reproduce-table", "table_only=true", "budget=smoke", "seeds=1", "mazes=umaze",
            f"records_dir={tmp_path / 'records'}", f"out_dir={tmp_path / 'out'}"]
    err = _one_line_error(capsys, [*argv, "eval.final_episodes=7"])
    assert err.startswith("vdiff: error: table_only=true with eval.final_episodes=7: no record "
                          f"in {tmp_path / 'records'} was made with them ("), err
    assert not (tmp_path / "out").exists()
    assert main(argv) == 0  # without them the recorded cell is served
    cells = json.loads((tmp_path / "out" / "table.json").read_text())["cells"]
    served = [c for c in cells if (c["column"], c["maze"], c["seed"]) == ("vd", "umaze", 0)]
    assert [(c["status"], c["record"]) for c in served] == [("recorded", str(recorded_vd.cache))]


@pytest.mark.parametrize("a, b", [("table_only", "from_released"), ("table_only", "force"),
                                  ("from_released", "force"), ("dry_run", "from_released"),
                                  ("dry_run", "table_only")])
def test_contradictory_table_switches_are_refused(capsys, tmp_path, a, b):
    err = _one_line_error(capsys, ["reproduce-table", f"{a}=true", f"{b}=true",
                                   f"run_dir={tmp_path / 'runs'}", f"out_dir={tmp_path / 'out'}"])
    assert f"{a}=true and {b}=true contradict each other: " in err
    assert not any(tmp_path.iterdir())


def _released_table(tmp_path, cell, release: str) -> Path:
    """A smoke table folder whose recorded cell ``cell`` has the release ``release`` in its
    place: its own model, one of another maze, or none (and then its record)."""
    import json

    from vdiff.config import load_config
    from vdiff.release import release_checkpoint, sha256, write_index

    (tmp_path / "releases").mkdir()
    if release != "missing":
        maze = "medium" if release == "another maze" else cell.maze
        cfg = load_config([f"maze={maze}", "budget=smoke", "variant=vd", "seed=0"])
        ckpt = _checkpoint_of(cfg, tmp_path / "model.ckpt")
        release_checkpoint(ckpt, cell.release)
        ckpt.unlink()
        write_index(tmp_path / "releases")
        record = json.loads(cell.cache.read_text())
        cell.cache.write_text(json.dumps({**record, "model_sha256": sha256(cell.release)}))
    return cell.release


@pytest.mark.parametrize("release", ["missing", "another maze", "changed since recorded",
                                     "truncated"])
def test_from_released_refuses_a_bad_release_before_evaluating(capsys, tmp_path, monkeypatch,
                                                              recorded_vd, release):
    import vdiff.evaluation.report as report

    def no_episodes(*args, **kwargs):
        raise AssertionError("evaluated before every release was checked")

    monkeypatch.setattr(report, "evaluate_planner", no_episodes)
    path = _released_table(tmp_path, recorded_vd, release)
    says = {"missing": f"no such release, and {recorded_vd.cache} was made with it",
            "another maze": "its metadata is of another model than vd umaze seed0 asks for: "
                            "maze.name='medium' (not 'umaze')",
            "changed since recorded": f"is not the {{}}... {recorded_vd.cache} was made with",
            "truncated": "not a readable safetensors file (truncated"}[release]
    if release in ("changed since recorded", "truncated"):
        from vdiff.release import sha256, write_index

        recorded = sha256(path)
        whole = path.read_bytes()
        path.write_bytes(whole[: len(whole) // 2] if release == "truncated" else whole[:-1] + b"\0")
        if release != "truncated":  # re-indexed: only its record still names the old file
            write_index(tmp_path / "releases")
        says = says.format(recorded[:12])
    err = _one_line_error(capsys, [
        "reproduce-table", "from_released=true", "budget=smoke", "seeds=1", "mazes=umaze",
        "columns=vd", f"records_dir={tmp_path / 'records'}", f"releases_dir={tmp_path / 'releases'}",
        f"run_dir={tmp_path / 'runs'}", f"out_dir={tmp_path / 'out'}"])
    assert err.startswith(f"vdiff: error: {path}: ") and says in err, err
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()


def test_resume_of_a_run_whose_checkpoints_all_fail_to_load_is_refused(capsys, tmp_path):
    ckpts = tmp_path / "runs" / load_config(["budget=smoke"]).run_name / "checkpoints"
    ckpts.mkdir(parents=True)
    (ckpts / "last.ckpt").write_bytes(b"")  # not started over from step 0 on top of it
    err = _one_line_error(capsys, ["train", "budget=smoke", "resume=true",
                                   f"run_dir={tmp_path / 'runs'}"])
    assert f"resume=true: no checkpoint of {ckpts} can be loaded ({ckpts / 'last.ckpt'}: " in err
    # nothing written (the writer lock of a folder that was there stays, as for any run)
    assert not (ckpts.parent / "config.yaml").exists()
    assert [p.name for p in ckpts.iterdir()] == ["last.ckpt"]
