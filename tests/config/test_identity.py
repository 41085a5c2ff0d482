"""Every cache key is a selection of one config by the roles its schema declares."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path

import pytest

from vdiff.config import ConfigError, config_to_dict, load_config
from vdiff.config.identity import (
    RESUMABLE,
    folder_config,
    folder_hash,
    result_config,
    training_config,
    training_hash,
)
from vdiff.config.roles import EVALUATION, LABEL, MACHINE, MODEL, ROLES, select, setting
from vdiff.config.schema import PlannerConfig, RunConfig

REPO = Path(__file__).resolve().parents[2]


def _leaves(cls: type, prefix: str = "") -> list[tuple[str, dataclasses.Field]]:
    out = []
    for f in dataclasses.fields(cls):
        factory = f.default_factory
        if isinstance(factory, type) and dataclasses.is_dataclass(factory):
            out += _leaves(factory, f"{prefix}{f.name}.")
        else:
            out.append((f"{prefix}{f.name}", f))
    return out


def test_every_declared_role_is_a_known_one():
    from vdiff.baselines.config import SCHEMAS

    for schema in (RunConfig, *SCHEMAS.values()):
        for dotted, f in _leaves(schema):
            assert f.metadata.get("role", MODEL) in ROLES, dotted
    with pytest.raises(ValueError, match="role must be one of"):
        setting(1, role="weights")


def test_each_key_keeps_the_roles_it_is_for():
    """The training key has the model alone, the result key the model and its evaluation;
    neither has labels or the machine, and a run folder's key is the training key less how
    long it trains."""
    plain = config_to_dict(load_config(["train.num_threads=1"]))
    training, result, folder = training_config(plain), result_config(plain), folder_config(plain)
    assert "eval" not in training and "variant" not in training and "budget" not in training
    assert "num_threads" not in training["train"] and "progress" not in training["train"]
    assert training["train"]["max_steps"] == 13_000 and "max_steps" not in folder["train"]
    assert "task" not in training["maze"] and result["maze"]["task"] == "single"
    assert result["eval"]["final_episodes"] == 100 and "figure" not in result["eval"]
    assert "name" not in result["eval"]["planner"]  # the preset's label
    assert "param" not in result and "run_dir" not in result and "resume" not in result
    assert "num_threads" not in result["train"] and "val_batches" not in result["train"]
    assert result["diffusion"] == {**training["diffusion"], "eta": 0.0}


def test_eta_is_part_of_the_model_only_while_the_vlb_weights_read_it():
    plain = load_config([])
    assert training_hash(plain) == training_hash(load_config(["diffusion.eta=0.5"]))
    vlb = load_config(["diffusion.vlb_term=true"])
    assert training_hash(vlb) != training_hash(load_config(["diffusion.vlb_term=true",
                                                            "diffusion.eta=0.5"]))
    assert training_config(vlb)["diffusion"]["eta"] == 0.0


def test_machine_labels_and_evaluation_do_not_change_the_model_keys():
    base = load_config([])
    for override in ("train.num_threads=1", "train.progress=false", "run_dir=/tmp/x",
                     "eval.final_episodes=7", "planner=mppi", "maze.task=multi",
                     "train.val_batches=2", "eval.also=[mppi]", "data.num_workers=2"):
        other = load_config([override])
        assert training_hash(other) == training_hash(base), override
        assert folder_hash(other) == folder_hash(base), override
    longer = load_config(["train.max_steps=20000"])
    assert folder_hash(longer) == folder_hash(base) and training_hash(longer) != training_hash(base)
    assert result_config(config_to_dict(load_config(["planner=mppi"]))) != \
        result_config(config_to_dict(base))
    assert result_config(config_to_dict(load_config(["train.num_threads=1"]))) == \
        result_config(config_to_dict(base))


def test_resumable_settings_are_the_ones_outside_the_folder_key():
    assert {"train.max_steps", "train.max_minutes", "train.num_threads", "eval",
            "run_dir", "resume"} <= set(RESUMABLE)
    assert not {"train.lr", "model.dim", "seed", "data.segmentation"} & set(RESUMABLE)


def test_neutral_settings_stay_out_until_set():
    """A setting declared with a neutral value (added after results were recorded) is in
    no key while it holds that value: the keys made before it existed still match."""
    plain = config_to_dict(load_config([]))
    assert "tie_break" not in plain["eval"]["planner"]
    assert "arrival" not in plain["data"]
    held = config_to_dict(load_config(["variant=arrive"]))
    assert held["data"]["arrival"] == "hold"
    assert select({"data": {"arrival": "none", "seed": 3}}, RunConfig, set(ROLES)) == \
        {"data": {"seed": 3}}


def test_unknown_keys_take_their_sections_role():
    """A config written by an older (or newer) vdiff may hold keys the schema lost."""
    plain = {"train": {"lr": 1.0, "old_knob": 2}, "eval": {"old_eval_knob": 1}}
    assert training_config(plain) == {"train": {"lr": 1.0, "old_knob": 2}}
    assert result_config(plain)["eval"] == {"old_eval_knob": 1}


def test_a_baseline_cell_is_keyed_by_its_own_algorithm_only():
    """Each baseline has its own schema: IQL's defaults are no part of a CQL config or key,
    and a CQL config stored while one schema held every algorithm keys the same."""
    from vdiff.baselines.config import (
        CQLConfig,
        IQLParams,
        baseline_config_to_dict,
        comparable,
        config_from_dict,
        load_baseline_config,
        training_identity,
    )

    loaded = load_baseline_config("cql", "umaze", ["budget=smoke"])
    cql = baseline_config_to_dict(loaded)
    assert type(loaded) is CQLConfig and not {"iql", "mppi"} & set(cql)
    key = comparable(cql)
    assert "cql" in key and "budget" not in key and key == result_config(cql, CQLConfig)
    old = {**json.loads(json.dumps(cql)), "iql": {"expectile": 0.9}, "mppi": {"samples": 3}}
    assert comparable(old) == key and config_from_dict(old) == loaded
    with pytest.raises(ConfigError, match="^name: must be one of"):
        config_from_dict({**cql, "name": "bc"})
    assert not hasattr(config_from_dict(old), "iql") and IQLParams().expectile == 0.7
    identity = training_identity(load_baseline_config("cql", "umaze", ["budget=smoke"]))
    assert set(identity) == {"name", "maze", "seed", "data", "train", "cql"}
    assert not {"progress", "max_minutes", "num_threads", "device", "log_every"} & \
        set(identity["train"])
    assert identity["train"]["ckpt_every"] == cql["train"]["ckpt_every"]


def test_a_compared_planner_is_keyed_by_its_settings_not_its_name():
    from vdiff.compare import Row

    paper = load_config(["planner=paper"]).eval.planner
    renamed = dataclasses.replace(paper, name="the seed's MPPI")
    assert Row("a", paper).key == Row("b", renamed).key
    assert Row("a", paper).key != Row("a", dataclasses.replace(paper, k=8)).key
    fractions = dataclasses.replace(paper, combine="select", goals=dataclasses.replace(
        paper.goals, arrival_fractions=[1, 0.5]))
    assert Row("a", fractions).key == Row("a", dataclasses.replace(fractions, goals=dataclasses.replace(
        fractions.goals, arrival_fractions=[1.0, 0.5]))).key


def test_planner_settings_are_evaluation_settings():
    for dotted, f in _leaves(PlannerConfig):
        assert f.metadata.get("role", EVALUATION) in (EVALUATION, LABEL), dotted
    assert MACHINE not in {f.metadata.get("role") for _, f in _leaves(PlannerConfig)}


def test_version_one_records_migrate_to_the_cells_current_key(tmp_path):
    """A record keyed by the old hand-kept list (it held labels and train.val_batches) is
    rewritten with the key its cell has now, its returns untouched, and then served."""
    from vdiff.migrate import migrate
    from vdiff.reproduce.cells import BY_KEY, RECORD_VERSION, Options, config_hash, resolve_cell
    from vdiff.reproduce.records import cached_record

    opts = Options(records_dir=str(tmp_path / "records"), run_dir=str(tmp_path / "runs"))
    cell = resolve_cell(BY_KEY["vd"], "umaze", 0, opts)
    old_config = json.loads(json.dumps(config_to_dict(cell.cfg)))
    for section, key in (("train", "progress"), ("train", "num_threads"), (None, "run_dir"),
                         (None, "resume"), ("eval", "figure")):
        (old_config[section] if section else old_config).pop(key, None)
    from vdiff.evaluation.scores import summarize

    v1 = {"record_version": 1, "column": "vd", "maze": "umaze", "seed": 0, "budget": "cpu",
          "config_hash": config_hash(old_config), "returns": [3.0, 4.0],
          **summarize([3.0, 4.0], "umaze"), "config": old_config, "knowledge": "none"}
    assert v1["config_hash"] != cell.config_hash  # the old key: labels, val_batches in it
    cell.cache.parent.mkdir(parents=True)
    cell.cache.write_text(json.dumps(v1))
    assert cached_record(cell)["returns"] == [3.0, 4.0]  # migrated in memory when read
    changes = migrate([tmp_path / "records"])
    assert len(changes) == 1 and f"version 1 -> {RECORD_VERSION}" in changes[0]
    stored = json.loads(cell.cache.read_text())
    assert stored["config_hash"] == cell.config_hash and stored["returns"] == [3.0, 4.0]
    assert stored["record_version"] == RECORD_VERSION and stored["config"] == cell.config
    assert migrate([tmp_path / "records"]) == []  # once


def test_compared_planner_results_are_renamed_to_their_new_key(tmp_path):
    from vdiff.compare import Row
    from vdiff.migrate import migrate

    planner = load_config(["planner=mppi"]).eval.planner
    settings = dataclasses.asdict(planner)
    old = tmp_path / "model-select-receding-0123456789-seed1.json"
    old.write_text(json.dumps({"planner_settings": settings, "train_seed": 1, "label": "x",
                               "maze": "umaze", "knowledge": "dynamics+map"}))
    # a plain `vdiff eval` result (no grid row, no label) keeps the name it was given; its
    # planner and its model's stored config, flat as key version 2 wrote them, move to parts
    flat = {"name": "mppi", "k": 16, "scorer": "model", "replan": "receding", "replan_every": 32,
            "warm_start": 0.25, "arrival_fractions": [1.0, 0.5]}
    (tmp_path / "my_eval.json").write_text(json.dumps({
        "planner_settings": flat, "train_seed": 1, "config": {"seed": 1, "eval": {
            "sampler": "ddpm", "planner": flat}}}))
    assert migrate([tmp_path], dry_run=True) and old.is_file()
    migrate([tmp_path])
    assert (tmp_path / f"{Row('x', planner).key}-seed1.json").is_file() and not old.exists()
    mine = json.loads((tmp_path / "my_eval.json").read_text())
    in_parts = {"name": "mppi", "k": 16, "scorer": {"kind": "model"},
                "replan": {"kind": "receding", "every": 32, "warm_start": 0.25},
                "goals": {"arrival_fractions": [1.0, 0.5]}}
    assert mine["planner_settings"] == in_parts and mine["train_seed"] == 1
    assert mine["config"] == {"seed": 1, "eval": {"sampler": "ddpm", "planner": in_parts}}
    assert migrate([tmp_path]) == []  # once


def test_migrate_walks_a_folder_past_other_outputs(tmp_path):
    """In a folder, a JSON file with none of a result's keys (an audit's output, the table, a
    list of reference scores) is another output, left alone; one with one of them must be a
    result, and an unreadable one is named."""
    from vdiff.migrate import migrate

    (tmp_path / "audit.json").write_text(json.dumps({"maze": "umaze", "decisions": []}))
    (tmp_path / "scores.json").write_text("[1, 2]")
    assert migrate([tmp_path]) == []
    broken = tmp_path / "broken.json"
    broken.write_text(json.dumps({"planner_settings": {"scorer": "sim", "retired": 1}}))
    with pytest.raises(ValueError, match="broken.json: its planner's settings cannot be moved "
                                         "to parts"):
        migrate([tmp_path])
    for text, says in (("{", r"not a result \(invalid JSON"), ("", r"not a result \(an empty")):
        broken.write_text(text)
        with pytest.raises(ValueError, match=f"broken.json: {says}"):
            migrate([tmp_path])
    assert json.loads((tmp_path / "audit.json").read_text()) == {"maze": "umaze", "decisions": []}


def test_compared_planner_results_get_their_rows_label_and_their_scorers_knowledge(tmp_path):
    """Results measured before labels said what a scorer knows (and before results did) take
    their grid row's label and the knowledge their stored settings' scorer declares."""
    from vdiff.compare import load_grid
    from vdiff.migrate import migrate

    rows = {row.planner.scorer.kind: row for row in load_grid("planners")
            if row.planner.k > 1 and row.planner.scorer.kind != "learned"}
    for scorer, knows, privileged in (("sim", "simulator", True), ("plan", "dynamics+map", False),
                                      ("model", "dynamics+map", False)):
        row = rows[scorer]
        path = tmp_path / f"{row.key}-seed0.json"
        data = {"planner_settings": dataclasses.asdict(row.planner), "train_seed": 0,
                "label": "old words", "maze": "umaze", "privileged": privileged}
        path.write_text(json.dumps(data))
        migrate([tmp_path])
        stored = json.loads(path.read_text())
        assert stored["label"] == row.label and stored["knowledge"] == knows, stored
        assert stored["label"].endswith(f"{knows})")
    # a result whose privileged flag contradicts its scorer is refused, not relabelled
    data["privileged"] = True
    data.pop("knowledge", None)
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError, match="its planner knows dynamics\\+map, but the result says "
                                         "privileged=True"):
        migrate([tmp_path])
    # and one that says another label than its planner's parts read, whichever label
    for says in ("none", "map", "simulator"):
        data.update(privileged=says == "simulator", knowledge=says)
        path.write_text(json.dumps(data))
        with pytest.raises(ValueError, match=f"it knows '{re.escape(says)}', but its planner's "
                                             "parts read 'dynamics\\+map'"):
            migrate([tmp_path])


def test_a_result_whose_knowledge_cannot_be_told_is_one_line_naming_it(tmp_path, capsys):
    from vdiff.cli import main

    grid = tmp_path / "grid.json"  # a flat setting this checkout does not have
    grid.write_text(json.dumps({"planner_settings": {"scorer": "sim", "k": 16, "retired": 1},
                                "train_seed": 0, "label": "x"}))
    parted = tmp_path / "parted.json"  # and one of a part
    parted.write_text(json.dumps({"planner_settings": {"scorer": {"kind": "sim", "retired": 1},
                                                       "k": 16},
                                  "train_seed": 0, "label": "x"}))
    record = tmp_path / "record.json"
    record.write_text(json.dumps({"column": "gone", "config_hash": "abc", "knowledge": None}))
    for path, says in ((grid, "its planner's settings cannot be moved to parts (eval.planner."
                              "retired: not a planner setting of key version 2)"),
                       (parted, "its planner's knowledge cannot be told from its settings "
                                "(ConfigError: scorer.retired: Key 'retired' not in 'ScorerConfig')"),
                       (record, "its column 'gone' is not a column of the table")):
        assert main(["migrate", str(path), "check=true"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and str(path) in err[0] and says in err[0], err


def test_a_table_record_without_knowledge_takes_its_columns(tmp_path):
    from vdiff.evaluation.scores import summarize
    from vdiff.migrate import migrate
    from vdiff.reproduce.cells import RECORD_VERSION

    record = tmp_path / "records" / "cpu" / "umaze" / "mppi" / "seed0.json"
    record.parent.mkdir(parents=True)
    for privileged, says in ((True, "knowledge None -> 'simulator'"), (False, None)):
        record.write_text(json.dumps({
            "column": "mppi", "maze": "umaze", "seed": 0, "budget": "cpu", "config_hash": "abc",
            "config": {}, "returns": [1.0], **summarize([1.0], "umaze"),
            "record_version": RECORD_VERSION, "privileged": privileged, "knowledge": None}))
        if says is None:  # MPPI plans on the simulator: a record that says otherwise is wrong
            with pytest.raises(ValueError, match="its column knows simulator"):
                migrate([tmp_path / "records"])
            continue
        assert any(says in line for line in migrate([tmp_path / "records"]))
        assert json.loads(record.read_text())["knowledge"] == "simulator"


def test_the_committed_results_are_at_the_current_key_version(tmp_path):
    """Nothing committed needs ``vdiff migrate`` (a fresh clone serves every record)."""
    from vdiff.migrate import DEFAULT_PATHS, migrate

    assert migrate([REPO / rel for rel in DEFAULT_PATHS], dry_run=True) == []


@pytest.mark.parametrize("content, says", [
    ("{\"column\": \"vd\", ", "not a result (invalid JSON: "),
    ("", "not a result (an empty file)"),
    ("[]", "not a result (a JSON list, not an object)"),
    ("future", "record version {v} is newer than this checkout's {current}: update vdiff"),
    ("{\"score\": 1.2}", "neither a table record nor a planner result"),
    ("missing", "no such folder"),
])
def test_migrate_names_a_file_that_is_no_result_and_changes_nothing(tmp_path, capsys, content,
                                                                   says):
    from vdiff.cli import main
    from vdiff.reproduce.cells import RECORD_VERSION

    path = tmp_path / "results.json"
    if content == "future":
        content = json.dumps({"column": "vd", "config_hash": "abc",
                              "record_version": RECORD_VERSION + 1})
    if content == "missing":
        path = tmp_path / "resluts"
    else:
        path.write_text(content)
    before = {p: p.read_text() for p in tmp_path.iterdir()}
    assert main(["migrate", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    said = says.format(v=RECORD_VERSION + 1, current=RECORD_VERSION)
    assert len(err) == 1 and err[0].startswith("vdiff: error: ") and said in err[0], err
    assert str(path) in err[0]
    assert {p: p.read_text() for p in tmp_path.iterdir()} == before  # nothing made or changed
