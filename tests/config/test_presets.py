"""Named planners: presets of conf/planner/ with per-maze entries (vdiff, learned), composed
on the evaluated model's maze by every caller; and their mistakes, one line each."""

from __future__ import annotations

import json
import shutil
from dataclasses import replace
from pathlib import Path

import pytest

from vdiff.cli import main
from vdiff.cli.planner import eval_config
from vdiff.config import ConfigError, load_config
from vdiff.config.loading import planner_preset
from vdiff.config.schema import MAZE_NAMES
from vdiff.config.table import load_table

ROOT = Path(__file__).resolve().parents[2]

# Table I's learned-scorer and vdiff columns as conf/table/paper.yaml listed them before
# they named presets (`evaluate`, then `evaluate_on` of the maze): a preset resolving to
# anything else would move the committed records' keys
_LEARNED = ["planner=mppi", "eval.planner.scorer.kind=learned", 'eval.planner.scorer.dynamics="{dynamics}"',
            "eval.planner.scorer.contact=smooth", "eval.planner.scorer.contact_level=0.1"]
_VDIFF = ["planner=mppi", "eval.planner.scorer.kind=learned", 'eval.planner.scorer.dynamics="{dynamics}"',
          "eval.planner.scorer.tie_break=closest", "eval.planner.scorer.contact=smooth"]
_SIGHT = ["eval.planner.goals.waypoint=sight", "eval.planner.scorer.tie_break=geodesic"]
# the denoising steps and K since the planning-cost study (U-Maze's presets, Medium's vdiff
# planner; their records re-made)
_COST = ["eval.planner.sampling_steps=8", "eval.planner.k=12"]
FORMER = {
    "learned": {
        "umaze": [*_LEARNED, "eval.planner.scorer.contact_sigma=2.0", *_COST],
        "medium": [*_LEARNED, "eval.planner.scorer.contact_level=0.5", "eval.planner.scorer.fill_holes=1.0",
                   *_SIGHT, "eval.planner.replan.cold_stall=0.5"],
        "large": [*_LEARNED, *_SIGHT]},
    "vdiff": {
        "umaze": [*_VDIFF, *_COST],
        "medium": [*_VDIFF, "eval.planner.replan.cold_stall=0.5", *_COST],
        "large": [*_VDIFF, "eval.planner.scorer.contact_level=0.1", *_SIGHT,
                  "eval.planner.replan.cold_stall=0.5"]},
}


@pytest.mark.parametrize("maze", MAZE_NAMES)
@pytest.mark.parametrize("preset", sorted(FORMER))
def test_a_preset_resolves_on_each_maze_to_the_tables_former_overrides(preset, maze):
    got = load_config([f"maze={maze}", f"planner={preset}"]).eval.planner
    want = load_config([f"maze={maze}", *FORMER[preset][maze]]).eval.planner
    assert got.name == preset  # a label: not part of any key
    assert replace(got, name=want.name) == want


def test_each_maze_gets_its_own_entry_and_the_table_names_the_presets():
    by_maze = {m: load_config([f"maze={m}", "planner=vdiff"]).eval.planner for m in MAZE_NAMES}
    assert [by_maze[m].replan.cold_stall for m in MAZE_NAMES] == [0.0, 0.5, 0.5]
    assert [by_maze[m].scorer.tie_break for m in MAZE_NAMES] == ["closest", "closest", "geodesic"]
    table = load_table("paper")
    assert table.column("vdiff").evaluate == ("planner=vdiff",)
    assert table.column("vd_mppi_learned").evaluate == ("planner=learned",)


def test_planner_vdiff_on_the_medium_release_evaluates_as_the_tables_medium_cell(monkeypatch):
    """The README's line: the maze and budget come from the release's own config, and the
    evaluation is the one the committed record of that cell was made with."""
    from vdiff.planning.bundle import load_planner
    from vdiff.reproduce.cells import BY_KEY, Options, resolve_cell

    monkeypatch.chdir(ROOT)
    release = load_planner("releases/cpu/medium/arrive/seed0.safetensors")
    got = eval_config(["planner=vdiff"], release.cfg)
    cell = resolve_cell(BY_KEY["vdiff"], "medium", 0, Options())
    assert got == cell.evaluated.eval
    assert got.planner.replan.cold_stall == 0.5 and got.sampling_steps == 32  # Medium's, cpu's
    assert got.planner.scorer.dynamics == "releases/cpu/medium/dynamics/seed0.safetensors"
    record = json.loads((ROOT / "results/records/cpu/medium/vdiff/seed0.json").read_text())
    assert cell.config_hash == record["config_hash"]


def _conf(tmp_path: Path) -> Path:
    conf = tmp_path / "conf"
    shutil.copytree(ROOT / "conf", conf)
    return conf


def test_a_maze_without_an_entry_or_a_bad_name_is_one_line_exit_2(tmp_path, monkeypatch, capsys):
    conf = _conf(tmp_path)
    path = conf / "planner" / "vdiff.yaml"
    path.write_text(path.read_text().replace("  umaze: {}\n", ""))
    mppi = conf / "planner" / "mppi.yaml"  # whose entries vdiff inherits
    umaze = "  umaze:\n    eval: {planner: {sampling_steps: 8, k: 12}}\n"
    assert umaze in mppi.read_text()
    mppi.write_text(mppi.read_text().replace(umaze, ""))
    monkeypatch.setenv("VDIFF_CONF_DIR", str(conf))
    for words, says in (
            (["planner=vdiff"], "planner: vdiff has no per_maze entry for maze 'umaze' "
                                "(it has medium, large)"),
            (["planner=nope"], "planner: unknown option 'nope', choose from"),
            # a preset training would watch: refused before the training starts
            (["eval.also=[vdiff]"], "eval.also: planner: vdiff has no per_maze entry"),
            (["eval.also=[nope]"], "eval.also: unknown planner preset 'nope'")):
        assert main(["config", *words]) == 2, words
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and says in err, err
    assert main(["config", "maze=medium", "planner=vdiff"]) == 0  # the mazes it names
    assert "cold_stall: 0.5" in capsys.readouterr().out


def test_a_preset_extends_another_and_a_bad_parent_is_one_line(tmp_path):
    conf = _conf(tmp_path)
    (conf / "planner" / "mine.yaml").write_text(
        "extends: mppi\neval: {planner: {name: mine, k: 4}}\n")
    mine = load_config(["planner=mine"], root=conf).eval.planner
    assert mine == replace(load_config(["planner=mppi"]).eval.planner, name="mine", k=4)
    (conf / "planner" / "mine.yaml").write_text("extends: nope\n")
    with pytest.raises(ConfigError, match=r"^planner\.mine\.extends: no option 'nope'"):
        load_config(["planner=mine"], root=conf)


def test_training_watches_a_preset_on_its_own_maze():
    from vdiff.training.callbacks import PlanningEvalCallback

    cfg = load_config(["maze=large", "eval.also=[vdiff,mppi]"])
    callback = PlanningEvalCallback.of_run(cfg)
    assert callback.also["vdiff"] == planner_preset("vdiff", cfg)
    assert callback.also["vdiff"].goals.waypoint == "sight"  # Large's entry
    assert planner_preset("vdiff").goals.waypoint == "none"  # not U-Maze's


def test_the_grid_and_the_sweep_compose_a_preset_on_their_maze(tmp_path, capsys):
    from vdiff.compare import load_grid
    from vdiff.sweeps import horizon

    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "g.yaml").write_text("rows:\n  - {label: v, preset: vdiff}\n")
    (umaze,), (medium,) = (load_grid("g", root=tmp_path, maze=m) for m in ("umaze", "medium"))
    assert (umaze.planner.replan.cold_stall, medium.planner.replan.cold_stall) == (0.0, 0.5)
    assert umaze.key != medium.key and medium.planner.scorer.dynamics == "{dynamics}"
    assert medium.for_model("cpu", "medium").scorer.dynamics == \
        "releases/cpu/medium/dynamics/seed0.safetensors"
    args = horizon.parse_args(["--maze", "large", "--budget", "smoke", "planner=vdiff"])
    values = {"parameterization": "v", "T": 4, "H": 16, "eta": 0.0, "sampling_fraction": 1.0}
    assert horizon.trial_config(args, values).eval.planner == planner_preset(
        "vdiff", load_config(["maze=large", "budget=smoke"]))
    # a preset whose dynamics model is not released for the sweep's budget: before any trial
    assert horizon.main(["--budget", "smoke", "--results-dir", str(tmp_path / "r"),
                         "--models-dir", str(tmp_path / "m"), "planner=vdiff"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1, err
    assert "eval.planner.scorer.dynamics: vdiff plans with the released dynamics model of budget " \
           "smoke, maze umaze: no releases/smoke/umaze/dynamics/seed0.safetensors" in err
