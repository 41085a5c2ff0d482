"""`vdiff reproduce-table`: the whole Table I on the smoke budget, then served from the cache;
what the cache key ignores; adopting finished runs; runs busy elsewhere; the GPU script's
failure without a GPU."""

from __future__ import annotations

import importlib.util
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import pytest

from vdiff.config import load_config
from vdiff.config.schema import ConfigError
from vdiff.reproduce import COLUMN_KEYS, COLUMNS, Options, adoptable, reproduce_table, resolve_cell
from vdiff.reproduce.dryrun import _dry_run
from vdiff.reproduce.run import _check_folder

ROOT = Path(__file__).resolve().parents[1]
# The smoke budget, shorter still: 20 training steps, 2 episodes per evaluation.
PLANNER = ("train.max_steps=20", "eval.enabled=false", "eval.final_episodes=2")
BASELINE = ("train.steps=20", "eval.episodes=2")


def _opts(tmp_path: Path, seeds: int = 1) -> Options:
    return Options(budget="smoke", seeds=seeds, run_dir=str(tmp_path / "runs"),
                   records_dir=str(tmp_path / "records"), releases_dir=str(tmp_path / "releases"),
                   overrides=PLANNER, baseline_overrides=BASELINE, progress=False)


def _column(key: str):
    return next(c for c in COLUMNS if c.key == key)


@pytest.mark.slow
def test_smoke_table_end_to_end_then_from_the_cache(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path / "data"))
    out = tmp_path / "results"
    table = reproduce_table(["umaze"], opts=_opts(tmp_path), out_dir=out, command="test")
    rows = {r["column"]: r for r in table["rows"] if r["maze"] == "umaze"}
    assert set(rows) == set(COLUMN_KEYS)
    for key, row in rows.items():
        assert row["status"] == "ok" and row["seeds_done"] == 1, (key, row["statuses"])
        assert math.isfinite(row["score_mean"]) and math.isfinite(row["score_se"])
        assert row["episodes_per_seed"] == [2]
    assert rows["vd_mppi"]["paper"] == 1.379 and rows["mppi"]["privileged"]
    assert rows["vd_mppi"]["knowledge"] == ["simulator"] and rows["vd_mppi"]["privileged"]
    assert rows["vd_mppi_model"]["knowledge"] == ["dynamics+map"]
    assert rows["vd"]["knowledge"] == rows["iql"]["knowledge"] == ["none"]
    assert rows["vd_mppi_learned"]["knowledge"] == ["none"]  # the dataset alone
    md = (out / "table.md").read_text()
    line = next(line for line in md.splitlines() if line.startswith("| U-Maze |"))
    assert "(paper 1.341)" in line and "not run" not in line
    link = md.split("[seed0](")[1].split(")")[0]
    assert (out / link).resolve() == (tmp_path / "records" / "smoke" / "umaze" / "mppi" /
                                      "seed0.json").resolve()  # a relative link to a record
    assert "| Medium | not run (paper 0.102) |" in md  # the mazes not run say so
    assert "table_notes.md" not in md  # the notes are about the committed cpu table only
    assert (out / "table.csv").read_text().count("\n") == 1 + 3 * len(COLUMNS)
    assert len(json.loads((out / "table.json").read_text())["cells"]) == 3 * len(COLUMNS)

    def refuse(*args, **kwargs):
        raise AssertionError("the second invocation must not train or evaluate")

    monkeypatch.setattr("vdiff.training.train.train", refuse)
    monkeypatch.setattr("vdiff.baselines.run.run_baseline", refuse)
    monkeypatch.setattr("vdiff.evaluation.report.evaluate_planner", refuse)
    from vdiff.cli import main

    dirs = ["--run-dir", str(tmp_path / "runs"), "--records-dir", str(tmp_path / "records"),
            "--releases-dir", str(tmp_path / "releases")]
    rc = main(["reproduce-table", *PLANNER, *(f"baseline.{o}" for o in BASELINE), "--quiet",
               "--mazes", "umaze", "--budget", "smoke", "--seeds", "1", *dirs,
               "--out-dir", str(out)])
    assert rc == 0  # a refused call would have failed its cell
    again = json.loads((out / "table.json").read_text())
    umaze = [r for r in again["rows"] if r["maze"] == "umaze"]
    assert all(s == "recorded" for r in umaze for s in r["statuses"].values())
    assert [r["score_mean"] for r in umaze] == [r["score_mean"] for r in rows.values()]
    first_md, first_csv = md, (out / "table.csv").read_text()
    return_table_checks(tmp_path, out, first_md, first_csv, dirs, monkeypatch, capsys)


def return_table_checks(tmp_path, out, first_md, first_csv, dirs, monkeypatch, capsys):
    """What survives a move to another machine: the records and the released models."""
    from vdiff.release import read_meta, sha256

    releases = tmp_path / "releases" / "smoke" / "umaze"
    assert sorted(p.parent.name for p in releases.rglob("seed0.safetensors")) == [
        "arrive", "cql", "diffuser", "dynamics", "iql", "vd"]  # every trained model, MPPI has none
    index = (tmp_path / "releases" / "README.md").read_text()  # rewritten as each one lands
    assert all(f"smoke / umaze / {c} / seed0" in index
               for c in ("arrive", "cql", "diffuser", "dynamics", "iql", "vd"))
    assert sha256(releases / "vd" / "seed0.safetensors") in index
    record = json.loads((tmp_path / "records" / "smoke" / "umaze" / "vd_mppi" /
                         "seed0.json").read_text())
    assert record["model"] == str(releases / "vd" / "seed0.safetensors")
    assert record["model_sha256"] == sha256(record["model"])
    assert len(record["returns"]) == 2 and record["eval_seed"] == 0
    assert record["threads"]["cpu_count"] >= 1 and record["planner"] == "paper"
    # the record's config is what the result depends on: the planner's settings, not its label
    assert record["config"]["eval"]["planner"]["scorer"]["kind"] == "sim"
    assert "name" not in record["config"]["eval"]["planner"] and "budget" not in record["config"]
    meta = read_meta(releases / "vd" / "seed0.safetensors")
    assert meta["global_step"] == 20 and meta["config"]["seed"] == 0
    ckpt = tmp_path / "runs" / load_config(["budget=smoke"]).run_name / "checkpoints" / "last.ckpt"
    assert (releases / "vd" / "seed0.safetensors").stat().st_size < ckpt.stat().st_size / 2

    # record and eval.json lost, the finished training kept: evaluated, never trained again
    kept = [tmp_path / "records" / "smoke" / "umaze" / "vd" / "seed0.json",
            ckpt.parents[1] / "eval.json"]
    for path in kept:
        path.rename(path.with_suffix(".kept"))
    capsys.readouterr()
    _dry_run(["umaze"], ["vd"], _opts(tmp_path), force=False)
    plan = capsys.readouterr().out
    assert "vd umaze seed0: trained in " in plan and "(step 20): evaluate  [train ~0 min" in plan
    for path in kept:
        path.with_suffix(".kept").rename(path)

    import shutil

    shutil.rmtree(tmp_path / "runs")  # a fresh clone: records and releases only
    table_only = tmp_path / "fresh"
    reproduce_table(["umaze"], opts=_opts(tmp_path), out_dir=table_only, run=False,
                    command="another command")

    def body(text):  # all but the line saying which invocation made it
        return [line for line in text.splitlines() if not line.startswith("- Made by")]

    assert body((table_only / "table.md").read_text().replace(str(table_only), str(out))) == \
        body(first_md.replace(str(out), str(out)))
    assert (table_only / "table.csv").read_text() == first_csv

    capsys.readouterr()
    _dry_run(["umaze"], ["vd", "mppi"], _opts(tmp_path), force=False)
    assert "vd umaze seed0: cached (model released)" in capsys.readouterr().out
    record_file = tmp_path / "records" / "smoke" / "umaze" / "vd" / "seed0.json"
    record_file.rename(record_file.with_suffix(".kept"))  # a record lost, its model kept
    _dry_run(["umaze"], ["vd"], _opts(tmp_path), force=False)
    text = capsys.readouterr().out
    assert f"vd umaze seed0: released: evaluate {releases / 'vd' / 'seed0.safetensors'}" in text
    record_file.with_suffix(".kept").rename(record_file)

    from vdiff.cli import main

    monkeypatch.undo()  # from here the released models are evaluated for real
    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path / "data"))
    checked = tmp_path / "checked"
    rc = main(["reproduce-table", "--from-released", *PLANNER,
               *(f"baseline.{o}" for o in BASELINE), "--quiet", "--mazes", "umaze",
               "--budget", "smoke", "--seeds", "1", *dirs, "--out-dir", str(checked)])
    assert rc == 0
    checks = {c["cell"]: c for c in json.loads((checked / "table.json").read_text())["checks"]}
    for key in ("vd", "vd_eta05", "vd_mppi", "vd_mppi_model", "vd_mppi_learned", "diffuser",
                "cql", "iql"):
        assert checks[f"{key} umaze seed0"]["status"] == "identical", checks
    assert checks["mppi umaze seed0"]["status"].startswith("no model")
    assert not (tmp_path / "runs" / "umaze").exists()  # nothing trained


def test_the_cache_key_ignores_where_and_how_fast_a_run_goes(tmp_path):
    base = resolve_cell(_column("vd"), "umaze", 0, _opts(tmp_path))
    same = resolve_cell(_column("vd"), "umaze", 0, Options(
        budget="smoke", seeds=1, run_dir=str(tmp_path / "elsewhere"),
        overrides=(*PLANNER, "train.num_threads=1", "train.ckpt_every=5"),
        baseline_overrides=BASELINE, progress=True))
    assert same.config_hash == base.config_hash
    more = resolve_cell(_column("vd"), "umaze", 0, _opts(tmp_path, seeds=2))
    assert more.config_hash == base.config_hash  # the seed count is not the seed
    other = resolve_cell(_column("vd"), "umaze", 1, _opts(tmp_path))
    assert other.config_hash != base.config_hash
    mppi = resolve_cell(_column("vd_mppi"), "umaze", 0, _opts(tmp_path))
    assert mppi.folder == base.folder and mppi.config_hash != base.config_hash
    assert mppi.evaluated.eval.planner.name == "paper"  # the paper's procedure
    assert mppi.evaluated.eval.planner.scorer.kind == "sim" and mppi.column.heading.endswith("†")
    ours = resolve_cell(_column("vd_mppi_model"), "umaze", 0, _opts(tmp_path))
    assert ours.evaluated.eval.planner.name == "mppi" and ours.folder == base.folder
    # the learned scorer's dynamics release, named from anywhere, is one cell: its path
    # relative to the repository enters the key, the path given runs the evaluation
    learned = [resolve_cell(_column("vd_mppi_learned"), "umaze", 0, Options(
        budget="smoke", seeds=1, releases_dir=d, overrides=PLANNER)) for d in ("releases", str(ROOT / "releases"))]
    assert learned[0].config_hash == learned[1].config_hash
    assert learned[0].config["eval"]["planner"]["scorer"]["dynamics"] == "releases/smoke/umaze/dynamics/seed0.safetensors"
    assert learned[1].evaluated.eval.planner.scorer.dynamics == str(ROOT / "releases/smoke/umaze/dynamics/seed0.safetensors")
    # a setting its preset chooses per maze (per_maze) reaches that maze's cell alone
    assert learned[0].evaluated.eval.planner.scorer.contact_sigma == 2.0
    medium = resolve_cell(_column("vd_mppi_learned"), "medium", 0, Options(
        budget="smoke", seeds=1, overrides=PLANNER))
    assert medium.evaluated.eval.planner.scorer.contact_sigma == 1.5


def _flat(planner: dict) -> dict:
    """A planner's settings in parts as key version 2 kept them, flat (``planner.MOVED``)."""
    from vdiff.config.planner import MOVED, PARTS

    out = {k: v for k, v in planner.items() if k not in PARTS}
    for old, new in MOVED.items():
        part, name = new.split(".")
        if name in planner.get(part, {}):
            out[old] = planner[part][name]
    return out


def test_a_learned_cell_is_keyed_by_its_dynamics_release_content(tmp_path):
    """A retrained dynamics model is another cell, though its release keeps its path; a
    record made before the key named the content is migrated to it (served, not redone)."""
    import hashlib

    from vdiff.reproduce.cells import config_hash
    from vdiff.reproduce.records import cached_record

    opts = _opts(tmp_path)
    path = tmp_path / "releases" / "smoke" / "umaze" / "dynamics" / "seed0.safetensors"
    missing = resolve_cell(_column("vd_mppi_learned"), "umaze", 0, opts)
    assert missing.config["eval"]["planner"]["scorer"]["dynamics_sha256"] is None  # not trained
    path.parent.mkdir(parents=True)
    path.write_bytes(b"first model")
    first = resolve_cell(_column("vd_mppi_learned"), "umaze", 0, opts)
    planner = first.config["eval"]["planner"]
    assert planner["scorer"]["dynamics_sha256"] == hashlib.sha256(b"first model").hexdigest()
    assert first.config_hash != missing.config_hash
    # as a record of version 2 kept it: the planner flat, no content of the dynamics file
    old = {k: v for k, v in _flat(planner).items() if k != "dynamics_sha256"}
    old_config = {**first.config, "eval": {**first.config["eval"], "planner": old}}
    first.cache.parent.mkdir(parents=True)
    from vdiff.evaluation.scores import summarize

    first.cache.write_text(json.dumps({
        "record_version": 2, "column": "vd_mppi_learned", "maze": "umaze", "seed": 0,
        "budget": "smoke", "config_hash": config_hash(old_config), "returns": [7.0],
        **summarize([7.0], "umaze"), "config": old_config, "knowledge": "none"}))
    assert cached_record(first)["returns"] == [7.0]
    from vdiff.migrate import migrate

    assert len(migrate([tmp_path / "records"])) == 1  # the content it was made with, pinned
    path.write_bytes(b"second model")
    second = resolve_cell(_column("vd_mppi_learned"), "umaze", 0, opts)
    assert second.config["eval"]["planner"]["scorer"]["dynamics"] == planner["scorer"]["dynamics"]
    assert second.config_hash != first.config_hash and cached_record(second) is None


def test_a_record_newer_than_the_checkout_is_neither_served_nor_replaced(tmp_path, monkeypatch):
    """An older checkout cannot compute a newer record's key: it would find no cached record
    and adopt or redo the cell over the committed one. It reports the cell failed instead."""
    from vdiff.reproduce.cells import RECORD_VERSION
    from vdiff.reproduce.run import obtain

    def refuse(*args, **kwargs):
        raise AssertionError("a newer record must not be replaced")

    monkeypatch.setattr("vdiff.reproduce.run.adoptable", refuse)
    monkeypatch.setattr("vdiff.reproduce.run._train_cell", refuse)
    cell = resolve_cell(_column("vd"), "umaze", 0, _opts(tmp_path))
    cell.cache.parent.mkdir(parents=True)
    newer = json.dumps({"record_version": RECORD_VERSION + 1, "column": "vd", "returns": [1.0]})
    cell.cache.write_text(newer)
    for run in (True, False):
        got = obtain(cell, opts=_opts(tmp_path), run=run)
        assert got.record is None and got.status.startswith(
            f"failed: its record is version {RECORD_VERSION + 1}, newer than this checkout's")
    assert cell.cache.read_text() == newer  # untouched


def test_eta_05_samples_the_eta_0_model_unless_eta_weighs_the_loss(tmp_path):
    """eta only sets the sampler's posterior variance, so VD eta=0.5 evaluates VD eta=0's
    checkpoint; with the VLB term on, eta weighs the loss and the column trains its own."""
    vd = resolve_cell(_column("vd"), "umaze", 0, _opts(tmp_path))
    eta = resolve_cell(_column("vd_eta05"), "umaze", 0, _opts(tmp_path))
    assert eta.column.depends == "vd" and eta.folder == vd.folder
    assert eta.evaluated.diffusion.eta == 0.5 and eta.config["diffusion"]["eta"] == 0.5
    assert eta.cfg.diffusion.eta == 0.0 and eta.config_hash != vd.config_hash
    vlb = Options(**{**_opts(tmp_path).__dict__,
                     "overrides": (*PLANNER, "diffusion.vlb_term=true")})
    own = resolve_cell(_column("vd_eta05"), "umaze", 0, vlb)
    assert own.column.depends is None and own.evaluated is None
    assert own.cfg.diffusion.eta == 0.5 and own.folder != vd.folder


def test_a_finished_baseline_run_is_adopted_when_its_config_matches(tmp_path):
    """E.g. runs/umaze/mppi-cpu/seed0, evaluated with one MuJoCo thread where the budget now
    says two: the thread count does not change the result, so its eval.json is reused."""
    from vdiff.baselines.config import baseline_config_to_dict, load_baseline_config

    cell = resolve_cell(_column("mppi"), "umaze", 0, _opts(tmp_path))
    old = load_baseline_config("mppi", "umaze", ["budget=smoke", "mppi.num_threads=1",
                                                 "eval.progress=false", *BASELINE])
    data = {"returns": [0.0, 30.0], "episodes": 2, "score_mean": 0.1, "score_se": 0.1,
            "commit": "abc1234", "config": baseline_config_to_dict(old)}
    cell.folder.mkdir(parents=True)
    (cell.folder / "eval.json").write_text(json.dumps(data))
    record = adoptable(cell)
    assert record is not None and record["commit"] == "abc1234"
    data["config"]["mppi"]["samples"] += 1
    (cell.folder / "eval.json").write_text(json.dumps(data))
    assert adoptable(cell) is None


def test_a_folder_with_another_training_is_refused_but_not_another_evaluation(tmp_path):
    from vdiff.config import config_to_yaml, load_config

    cell = resolve_cell(_column("vd"), "umaze", 0, _opts(tmp_path))
    cell.folder.mkdir(parents=True)
    base = ["budget=smoke", f"run_dir={tmp_path / 'runs'}", *PLANNER]
    (cell.folder / "config.yaml").write_text(config_to_yaml(load_config(
        [*base, "eval.final_episodes=7", "train.num_threads=1"])))
    _check_folder(cell)  # evaluation and machine settings may differ
    (cell.folder / "config.yaml").write_text(config_to_yaml(load_config([*base, "train.lr=1e-4"])))
    with pytest.raises(ConfigError, match="train.lr"):
        _check_folder(cell)


def test_a_run_another_process_writes_is_left_alone(tmp_path):
    from vdiff.reproduce.run import writer_elsewhere_says

    folder = tmp_path / "run"
    code = ("import time\nfrom vdiff.locks import writer_lock\n"
            f"with writer_lock({str(folder)!r}):\n    print('up', flush=True)\n    time.sleep(60)\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline() == "up\n"  # it holds the folder's writer lock
        assert "another process holds" in writer_elsewhere_says(folder)
    finally:
        proc.kill()
        proc.wait()
    assert writer_elsewhere_says(folder) is None  # its writer is gone: a killed run


@pytest.mark.slow
def test_the_same_table_run_twice_splits_its_cells(tmp_path, monkeypatch):
    """A cell another process is making is left for after the rest: the other process
    holds seed 0's lock until seed 1's record exists, which only a runner that moved on
    to seed 1 can write (one that waited would stall until the holder gives up)."""
    monkeypatch.setenv("VDIFF_DATA_DIR", str(tmp_path / "data"))
    opts = _opts(tmp_path, seeds=2)
    seed0, seed1 = (resolve_cell(_column("vd"), "umaze", s, opts) for s in (0, 1))
    code = ("import sys, time\nfrom pathlib import Path\nfrom vdiff.locks import exclusive\n"
            f"with exclusive({str(seed0.lock)!r}):\n"
            "    print('up', flush=True)\n    end = time.time() + 60\n"
            f"    while not Path({str(seed1.cache)!r}).is_file() and time.time() < end:\n"
            "        time.sleep(0.2)\n"
            f"    print('saw seed 1' if Path({str(seed1.cache)!r}).is_file() else 'gave up')\n")
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=ROOT, stdout=subprocess.PIPE,
                            text=True)
    try:
        assert proc.stdout.readline() == "up\n"
        from vdiff.reproduce.dryrun import Costs, _plan

        assert _plan(seed0, opts, False, Costs(opts))[0].startswith("being made by another")
        assert not _plan(seed1, opts, False, Costs(opts))[0].startswith("being made")
        table = reproduce_table(["umaze"], ["vd"], opts, out_dir=tmp_path / "out")
        assert proc.wait(timeout=5) == 0 and proc.stdout.read() == "saw seed 1\n"
    finally:
        proc.kill()
    # the holder let go without a record, so seed 0 was made here after seed 1
    assert seed0.cache.stat().st_mtime > seed1.cache.stat().st_mtime
    row = next(r for r in table["rows"] if (r["maze"], r["column"]) == ("umaze", "vd"))
    assert row["status"] == "ok" and row["seeds_done"] == 2


def test_gpu_script_stops_at_once_without_a_gpu(tmp_path):
    import torch

    if torch.cuda.is_available():
        pytest.skip("a GPU is there")
    env = {**os.environ, "RUN_DIR": str(tmp_path / "runs"), "OUT_DIR": str(tmp_path / "out"),
           "PY": sys.executable}
    proc = subprocess.run([str(ROOT / "scripts" / "gpu_table.sh")], env=env, capture_output=True,
                          text=True, timeout=120)
    assert proc.returncode == 2
    assert "needs a CUDA GPU" in proc.stderr and "before any work" in proc.stderr
    assert not (tmp_path / "runs").exists() and not (tmp_path / "out").exists()


def test_the_cpu_table_links_its_notes_from_anywhere(tmp_path):
    out = tmp_path / "elsewhere"
    (tmp_path / "rec").mkdir()  # no records yet (a missing folder is refused)
    table = reproduce_table(["umaze"], ["vd"], Options(budget="cpu", seeds=1,
                            run_dir=str(tmp_path / "runs"), records_dir=str(tmp_path / "rec"),
                            progress=False),
                            out_dir=out, run=False, command="test")
    assert table["rows"][0]["status"] != "ok"  # nothing ran
    md = (out / "table.md").read_text()
    link = md.split("[table_notes.md](")[1].split(")")[0]
    assert (out / link).resolve() == (ROOT / "results" / "table_notes.md").resolve()


def test_dry_run_names_the_dynamics_release_the_learned_column_evaluates_with(tmp_path, capsys):
    _dry_run(["umaze"], ["vd_mppi_learned"], _opts(tmp_path), force=False)
    plan = capsys.readouterr().out
    assert "{dynamics}" not in plan
    assert f"eval.planner.scorer.dynamics={tmp_path / 'releases' / 'smoke' / 'umaze' / 'dynamics' / 'seed0.safetensors'}" \
        in plan


def test_dry_run_estimates_a_new_cell_from_the_same_planner_on_its_maze(tmp_path):
    """A column never run on Large costs what its planner costs there, not the mean of its
    shorter mazes."""
    from vdiff.reproduce.dryrun import Costs

    opts = _opts(tmp_path)
    for column, maze, seconds in (("vd_mppi_learned", "large", 4980.0), ("vdiff", "umaze", 720.0),
                                  ("vd_mppi", "large", 60.0)):
        cell = resolve_cell(_column(column), maze, 0, opts)
        cell.cache.parent.mkdir(parents=True, exist_ok=True)
        cell.cache.write_text(json.dumps({"column": column, "maze": maze, "seed": 0,
                                          "eval_seconds": seconds, "config": cell.config}))
    cost = Costs(opts)
    assert cost.eval_minutes(resolve_cell(_column("vdiff"), "large", 0, opts)) == 83.0
    assert cost.eval_minutes(resolve_cell(_column("vdiff"), "umaze", 1, opts)) == 12.0
    # nothing alike on Medium: the column's own records elsewhere
    assert cost.eval_minutes(resolve_cell(_column("vdiff"), "medium", 0, opts)) == 12.0


def test_dry_run_estimates_training_from_the_records_of_its_column_on_its_maze(tmp_path):
    """A diffusion run costs what its column's earlier seeds on the maze cost, in-training
    evaluations and all, not the bare optimizer steps timed now (3x less on Medium)."""
    from vdiff.reproduce.dryrun import Costs

    opts = _opts(tmp_path)
    for column, maze, seconds, steps in (("vd", "umaze", 900.0, 60), ("iql", "medium", 300.0, 200)):
        cell = resolve_cell(_column(column), maze, 0, opts)
        cell.cache.parent.mkdir(parents=True, exist_ok=True)
        cell.cache.write_text(json.dumps({"column": column, "maze": maze, "seed": 0,
                                          "train_seconds": seconds, "train_steps": steps,
                                          "config": cell.config}))
    cost = Costs(opts)
    vd = resolve_cell(_column("vd"), "umaze", 1, opts)
    assert cost.train_minutes(vd) == vd.cfg.train.max_steps * 15.0 / 60 and not cost.measured
    # a baseline's step costs the same on another maze; a diffusion model's is timed there
    iql = resolve_cell(_column("iql"), "large", 1, opts)
    assert cost.train_minutes(iql) == iql.cfg.train.steps * 1.5 / 60 and not cost.measured
    medium = resolve_cell(_column("vd"), "medium", 0, opts)
    assert 0 < cost.train_minutes(medium) < vd.cfg.train.max_steps * 15.0 / 60 and cost.measured


def test_dry_run_rescales_a_record_to_this_machines_speed(tmp_path, monkeypatch):
    """A record made on a machine twice as slow as this one (its probe step took twice as
    long) costs half its recorded time here; one without a probe is taken as it is."""
    from vdiff.reproduce import dryrun
    from vdiff.training import steptime

    monkeypatch.setattr(steptime, "machine_probe_seconds", lambda: 0.05)
    opts = _opts(tmp_path)
    for column, probe in (("vd", 0.1), ("iql", None)):
        cell = resolve_cell(_column(column), "umaze", 0, opts)
        cell.cache.parent.mkdir(parents=True, exist_ok=True)
        cell.cache.write_text(json.dumps({
            "column": column, "maze": "umaze", "seed": 0, "train_seconds": 600.0,
            "train_steps": 60, "eval_seconds": 120.0, "config": cell.config,
            **({"machine_probe_s": probe} if probe else {})}))
    cost = dryrun.Costs(opts)
    iql = resolve_cell(_column("iql"), "umaze", 1, opts)
    assert cost.train_minutes(iql) == iql.cfg.train.steps * 10.0 / 60 and not cost.rescaled
    vd = resolve_cell(_column("vd"), "umaze", 1, opts)
    assert cost.train_minutes(vd) == vd.cfg.train.max_steps * 5.0 / 60 and cost.rescaled
    assert cost.eval_minutes(vd) == 1.0  # 120 s then, half as long here


def test_the_committed_release_index_lists_every_committed_release():
    """releases/README.md is what ``vdiff release --index`` writes for the files there now:
    every release, its cell and its sha256."""
    from vdiff.release import index_text

    assert (ROOT / "releases" / "README.md").read_text() == index_text(ROOT / "releases")


def test_the_readme_table_is_the_committed_table():
    """README.md's "ours" rows are written from results/table.json (scripts/readme_table.py):
    they are current, and a stale number or seed count is rewritten."""
    spec = importlib.util.spec_from_file_location("readme_table", ROOT / "scripts" / "readme_table.py")
    readme_table = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(readme_table)
    text = (ROOT / "README.md").read_text()
    table = json.loads((ROOT / "results" / "table.json").read_text())
    assert readme_table.refresh(text, table) == text
    assert readme_table.main(["--check"]) == 0
    large = next(r for r in table["rows"] if (r["maze"], r["column"]) == ("large", "vd"))
    stale = {**large, "score_mean": large["score_mean"] + 0.5, "seeds_done": 2}
    rows = [stale if r is large else r for r in table["rows"]]
    new = readme_table.refresh(text, {**table, "rows": rows})
    line = next(x for x in new.split("\n") if x.startswith("| **Large** ours |"))
    assert (f"| {stale['score_mean']:.3f} ± {large['score_se']:.3f} / {large['episode_se']:.3f} "
            "(2 seeds) |") in line
    assert new.count("\n") == text.count("\n") and new != text
    # a cell with no record yet says so instead of failing
    missing = {k: v for k, v in large.items() if k not in ("score_mean", "score_se")}
    rows = [{**missing, "status": "not run", "seeds_done": 1} if r is large else r
            for r in table["rows"]]
    line = next(x for x in readme_table.refresh(text, {**table, "rows": rows}).split("\n")
                if x.startswith("| **Large** ours |"))
    assert "| not run (1 seed) |" in line
    # cells go to columns by position, so a README table whose columns differ is refused
    moved = text.replace("| CQL | IQL |", "| IQL | CQL |", 1)
    with pytest.raises(ValueError, match="are not the table's"):
        readme_table.refresh(moved, table)


def test_a_table_record_that_knows_other_than_its_column_is_refused(tmp_path):
    """For every column and every label: a record that says another knowledge than its
    column declares, or a privileged flag that is not its label's, is named, never used."""
    from vdiff.config.choices import Knowledge, names
    from vdiff.evaluation.scores import summarize
    from vdiff.reproduce.cells import COLUMNS, RECORD_VERSION
    from vdiff.reproduce.records import read_record

    path = tmp_path / "seed0.json"
    for column in COLUMNS:
        for says in names(Knowledge):
            for flag in (False, True):
                path.write_text(json.dumps({
                    "column": column.key, "maze": "umaze", "seed": 0, "budget": "cpu",
                    "config_hash": "abc", "config": {}, "returns": [1.0],
                    **summarize([1.0], "umaze"), "record_version": RECORD_VERSION,
                    "privileged": flag, "knowledge": says}))
                if says != column.knows:
                    with pytest.raises(ValueError, match=f"its column {column.key} knows"):
                        read_record(path)
                elif flag != (says == "simulator"):
                    with pytest.raises(ValueError, match="but says privileged"):
                        read_record(path)
                else:
                    assert read_record(path)["knowledge"] == column.knows
