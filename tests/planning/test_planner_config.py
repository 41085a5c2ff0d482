"""eval.planner: the schema's names match the registries; presets compose; bad values fail
in one line naming the key."""

import re
from dataclasses import replace
from pathlib import Path

import pytest

from vdiff.config import ConfigError, load_config, schema
from vdiff.planning import COMBINERS, REPLANNING, SCORERS


def test_schema_names_match_the_registries():
    assert set(schema.SCORERS) == set(SCORERS)
    assert set(schema.COMBINERS) == set(COMBINERS)
    assert set(schema.REPLANNING) == set(REPLANNING)


def test_presets():
    assert load_config().eval.planner.k == 1  # the default is Diffuser's open loop
    paper = load_config(["planner=paper"]).eval.planner
    assert (paper.scorer.kind, paper.combine, paper.replan.kind) == ("sim", "mean", "anchored")
    # the seed paper's code: 16 candidates, exp(normalized score / 4), H - 1 step rollouts
    assert (paper.k, paper.temperature, paper.scorer.score, paper.scorer.rollout) == (
        16, 4.0, "normalized", "horizon")
    assert paper.scorer.rollout_from == "current" and paper.replan.num_segments == 4  # ours
    mppi = load_config(["planner=mppi", "eval.planner.k=4"]).eval.planner
    assert (mppi.name, mppi.scorer.kind, mppi.replan.kind, mppi.k) == ("mppi", "model",
                                                                      "receding", 4)
    assert mppi.replan.keep_previous and 0 < mppi.replan.warm_start < 1
    # candidates that arrive early
    assert mppi.goals.arrival_fractions == [1.0, 0.75, 0.5, 0.25]


@pytest.mark.parametrize("override", ["eval.planner.k=0", "eval.planner.scorer.kind=oracle",
                                      "eval.planner.temperature=-1",
                                      "eval.planner.replan.kind=often",
                                      "eval.planner.replan.warm_start=1.5",
                                      "eval.planner.replan.every=0",
                                      "eval.planner.scorer.score=raw",
                                      "eval.planner.scorer.rollout=forever",
                                      "eval.planner.scorer.rollout_from=middle"])
def test_bad_values_name_the_key(override):
    words = ["planner=paper", override] if ".replan." in override else [override]
    with pytest.raises(ConfigError, match=override.split("=")[0].replace(".", r"\.")):
        load_config(words)


def test_arrival_fractions_are_checked_and_a_grid_error_names_its_row(tmp_path):
    from vdiff.compare import load_grid

    mppi = load_config(["planner=mppi"]).eval.planner
    for bad in ([], [0.0, 1.0], [1.5], 0.5, ["a"]):
        with pytest.raises(ConfigError, match="eval.planner.goals.arrival_fractions"):
            replace(mppi, goals=replace(mppi.goals, arrival_fractions=bad)).validate()
    with pytest.raises(ConfigError, match="eval.planner.combine: mean averages"):
        replace(mppi, combine="mean").validate()
    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: ok, preset: mppi, set: {goals.arrival_fractions: [1, 0.5]}}\n"
        "  - {label: bad, preset: mppi, set: {goals: {arrival_fractions: 0.5}}}\n")
    with pytest.raises(ConfigError, match=r"g.yaml row 1 \(bad\): eval.planner.goals.arrival_fractions"):
        load_grid("g", root=tmp_path)
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: ints, preset: mppi, set: {goals.arrival_fractions: [1, 0.5]}}\n"
        "  - {label: floats, preset: mppi, set: {goals.arrival_fractions: [1.0, 0.5]}}\n")
    ints, floats = load_grid("g", root=tmp_path)
    assert ints.key == floats.key  # one setting, one result file


def test_a_grid_row_is_the_planner_vdiff_eval_composes_from_the_same_words(tmp_path):
    from vdiff.compare import load_grid
    from vdiff.planning.build import RELEASED_DYNAMICS as DYNAMICS

    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: l, preset: mppi, set: {scorer: {kind: learned, dynamics: "
        "'{dynamics}', contact: smooth}, scorer.contact_level: 0.1, replan.every: null, "
        "goals.arrival_fractions: [1, 0.5]}}\n")
    (row,) = load_grid("g", root=tmp_path)
    words = ["planner=mppi", "eval.planner.scorer.kind=learned",
             'eval.planner.scorer.dynamics="{dynamics}"', "eval.planner.scorer.contact=smooth",
             "eval.planner.scorer.contact_level=0.1", "eval.planner.replan.every=null",
             "eval.planner.goals.arrival_fractions=[1,0.5]"]
    assert row.planner == load_config(words).eval.planner
    assert row.planner.scorer.dynamics == DYNAMICS and row.planner.replan.every is None
    medium = row.for_model("cpu", "medium", releases="rel")
    assert medium.scorer.dynamics == "rel/cpu/medium/dynamics/seed0.safetensors"
    # nothing else changes
    assert replace(medium, scorer=replace(medium.scorer, dynamics=DYNAMICS)) == row.planner


def test_rollout_settings_need_a_scorer_that_rolls_out():
    """score / rollout_from apply to the model and sim scorers, rollout to those and the
    learned one; the plan scorer neither rolls out nor returns a return."""
    for override in ("eval.planner.scorer.score=normalized", "eval.planner.scorer.rollout=horizon",
                     "eval.planner.scorer.rollout_from=start"):
        key = override.split("=")[0]
        with pytest.raises(ConfigError, match=key.replace(".", r"\.")
                           + r": applies to eval\.planner\.scorer\.kind=model\|sim.* only, not "
                           r"eval\.planner\.scorer\.kind=plan"):
            load_config(["planner=mppi", "eval.planner.scorer.kind=plan", override])
        assert load_config(["planner=mppi", override]).eval.planner.scorer.kind == "model"


#: The learned scorer's own settings, each with a value other than its default.
LEARNED = {"dynamics": "m.safetensors", "uncertainty_weight": 0.5, "tie_break": "closest",
           "terminal": "geodesic", "contact": "smooth", "contact_sigma": 2.0,
           "contact_level": 0.1, "contact_levels": [0.1, 0.3], "fill_holes": 1.0}


@pytest.mark.parametrize("kind", ["plan", "model", "sim"])
@pytest.mark.parametrize("key", sorted(LEARNED))
def test_a_learned_scorer_setting_under_another_kind_is_refused_naming_it(key, kind):
    """A setting of the learned scorer's own block given with another scorer kind is
    refused, one line naming the key and the kind it applies to, not ignored."""
    value = LEARNED[key]
    words = ["planner=mppi", f"eval.planner.scorer.kind={kind}",
             f"eval.planner.scorer.{key}={value}"]
    with pytest.raises(ConfigError) as err:
        load_config(words)
    line = str(err.value)
    assert "\n" not in line and line.startswith(f"eval.planner.scorer.{key}: applies to "
                                                  "eval.planner.scorer.kind=learned only"), line
    assert f"not eval.planner.scorer.kind={kind}" in line, line


def test_the_learned_scorers_settings_apply_under_its_kind():
    """The same settings under kind=learned are taken (contact_levels with contact_level
    at 0.5, terminal with rollout=horizon: what each needs of its siblings)."""
    base = ["planner=mppi", "eval.planner.scorer.kind=learned",
            "eval.planner.scorer.dynamics=m.safetensors", "eval.planner.scorer.contact=smooth",
            "eval.planner.scorer.rollout=horizon"]
    for key, value in LEARNED.items():
        if key in ("contact", "dynamics"):
            continue
        scorer = load_config([*base, f"eval.planner.scorer.{key}={value}"]).eval.planner.scorer
        assert getattr(scorer, key) == value, key
    # what a setting needs of its siblings, each named
    for words, says in ((["eval.planner.scorer.contact=axis", "eval.planner.scorer.fill_holes=1"],
                         "eval.planner.scorer.fill_holes: applies to eval.planner.scorer.contact"
                         "=smooth only, not eval.planner.scorer.contact=axis"),
                        (["eval.planner.scorer.rollout=episode",
                          "eval.planner.scorer.terminal=geodesic"],
                         "eval.planner.scorer.terminal: applies to eval.planner.scorer.rollout="
                         "horizon only, not eval.planner.scorer.rollout=episode"),
                        (["eval.planner.scorer.dynamics=null"],
                         "eval.planner.scorer.dynamics: the learned scorer needs a model file")):
        with pytest.raises(ConfigError, match=re.escape(says)):
            load_config([*base, *words])


@pytest.mark.parametrize("key,value", [("every", 8), ("num_segments", 2), ("warm_start", 0.25),
                                       ("keep_previous", True), ("cold_stall", 0.5)])
def test_a_replan_setting_without_replanning_is_refused_naming_it(key, value):
    with pytest.raises(ConfigError, match=re.escape(
            f"eval.planner.replan.{key}: applies to eval.planner.replan.kind=anchored|receding "
            "only, not eval.planner.replan.kind=none")):
        load_config([f"eval.planner.replan.{key}={value}"])


def test_goals_on_the_map_need_the_learned_scorer_and_reach_needs_them():
    for words, says in (
            (["planner=mppi", "eval.planner.goals.waypoint=sight"],
             "eval.planner.goals.waypoint: walks the learned scorer's map: needs "
             "eval.planner.scorer.kind=learned, got 'sight'"),
            (["planner=mppi", "eval.planner.goals.subgoal=geodesic"],
             "eval.planner.goals.subgoal: walks the learned scorer's map"),
            (["planner=vdiff", "eval.planner.goals.reach=0.5"],
             "eval.planner.goals.reach: applies to subgoal=geodesic or waypoint=sight only")):
        with pytest.raises(ConfigError, match=re.escape(says)):
            load_config(words)
    goals = load_config(["maze=large", "planner=vdiff", "eval.planner.goals.reach=0.5"]
                        ).eval.planner.goals
    assert (goals.waypoint, goals.reach) == ("sight", 0.5)


@pytest.mark.parametrize("old,new", [("scorer", "scorer.kind"), ("replan", "replan.kind"),
                                     ("replan_every", "replan.every"),
                                     ("contact_level", "scorer.contact_level"),
                                     ("subgoal_reach", "goals.reach"),
                                     ("arrival_fractions", "goals.arrival_fractions")])
def test_a_flat_key_is_refused_with_its_part(old, new, capsys):
    """A key of the flat planner (key version 2) on the command line: one line naming it and
    the key it is now, exit code 2, before any work."""
    from vdiff.cli import main

    assert main(["train", f"eval.planner.{old}=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(
        f"vdiff: error: eval.planner.{old}: now eval.planner.{new}=..."), err


def test_a_stored_flat_planner_is_read_in_parts():
    """A checkpoint's or a release's config of key version 2 (its planner flat) loads as
    the same planner in parts; every flat setting has its part."""
    from vdiff.config import to_run_config
    from vdiff.config.loading import config_to_dict
    from vdiff.config.planner import MOVED, parts

    run = load_config(["maze=large", "planner=vdiff"])
    plain = config_to_dict(run)
    new = plain["eval"]["planner"]
    flat = {"name": "vdiff", "k": 16, "combine": "select", "temperature": 1.0,
            "scorer": "learned", "dynamics": "{dynamics}", "tie_break": "geodesic",
            "contact": "smooth", "contact_level": 0.1, "replan": "receding",
            "replan_every": 32, "num_segments": 4, "warm_start": 0.25, "keep_previous": True,
            "cold_stall": 0.5, "arrival_fractions": [1.0, 0.75, 0.5, 0.25], "waypoint": "sight"}
    assert parts(flat) == new and parts(new) is new
    stored = dict(plain, eval=dict(plain["eval"], planner=flat))
    assert to_run_config(stored) == run
    assert len(MOVED) == 24 and {v.split(".")[0] for v in MOVED.values()} == {
        "scorer", "replan", "goals"}
    with pytest.raises(ConfigError, match="eval.planner.retired: not a planner setting"):
        parts({**flat, "retired": 1})


def test_every_grid_label_ends_with_what_its_scorer_declares_it_knows():
    """The planner grid's labels are free text: each must end with the knowledge its row's
    scorer declares (the learned rows on the released U-Maze dynamics model), so that no
    row reads as knowing less than it does."""
    import re
    from pathlib import Path

    from vdiff.compare import load_grid
    from vdiff.planning.build import declared_knowledge

    repo = Path(__file__).resolve().parents[2]
    seen = set()
    for row in load_grid("planners"):
        planner = row.for_model("cpu", "umaze", releases=repo / "releases")
        knows = declared_knowledge(planner)
        tag = re.search(r"\((?:.*; )?(?:knows )?([a-z+]+)\)$", row.label)
        assert tag and tag.group(1) == knows, (row.label, knows)
        seen.add(str(knows))
    assert seen == {"none", "dynamics+map", "simulator"}


ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("words,says", [
    (["eval.planner.scorer.kind=plan", "eval.planner.scorer.contact=smooth"],
     "eval.planner.scorer.contact: applies to eval.planner.scorer.kind=learned only, not "
     "eval.planner.scorer.kind=plan, got 'smooth'"),
    (["planner=mppi", "eval.planner.scorer.tie_break=closest"],
     "eval.planner.scorer.tie_break: applies to eval.planner.scorer.kind=learned only, not "
     "eval.planner.scorer.kind=model, got 'closest'"),
    (["planner=mppi", "eval.planner.scorer.kind=plan", "eval.planner.scorer.rollout=horizon"],
     "eval.planner.scorer.rollout: applies to eval.planner.scorer.kind=model|sim|learned only, "
     "not eval.planner.scorer.kind=plan, got 'horizon'"),
    (["eval.planner.replan.every=16"],
     "eval.planner.replan.every: applies to eval.planner.replan.kind=anchored|receding only, not "
     "eval.planner.replan.kind=none, got 16"),
    (["planner=mppi", "eval.planner.replan.kind=none"],
     "eval.planner.replan.every: applies to eval.planner.replan.kind=anchored|receding only, not "
     "eval.planner.replan.kind=none, got 32"),
    (["planner=mppi", "eval.planner.goals.waypoint=sight"],
     "eval.planner.goals.waypoint: walks the learned scorer's map: needs "
     "eval.planner.scorer.kind=learned, got 'sight'"),
    (["eval.planner.goals.reach=0.5"],
     "eval.planner.goals.reach: applies to subgoal=geodesic or waypoint=sight only, got 0.5"),
    (["eval.planner.replan_every=16"], "eval.planner.replan_every: now eval.planner.replan.every=..."),
])
def test_vdiff_eval_refuses_a_setting_its_part_does_not_take_before_any_episode(
        words, says, capsys, monkeypatch):
    """A setting given to a part it does not apply to: exit code 2, one line naming the key
    (and the part's kind it applies to), no episode played."""
    from vdiff.cli import main

    def played(*args, **kwargs):
        raise AssertionError("an episode was played")

    monkeypatch.setattr("vdiff.evaluation.report.evaluate_checkpoint", played)
    monkeypatch.chdir(ROOT)
    assert main(["eval", "releases/cpu/umaze/vd/seed0.safetensors", *words, "episodes=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"vdiff: error: {says}  (-v shows the traceback)"], err


def test_a_planner_s_own_denoising_steps_win_over_eval_s_and_are_bounded_by_t(tmp_path):
    from vdiff.compare import load_grid

    both = load_config(["planner=mppi", "eval.planner.sampling_steps=8", "eval.sampling_steps=16"])
    assert both.eval.cold_steps(32) == 8
    assert both.eval.cold_steps(4) == 4  # a cost cap: a smaller model samples all its T
    # Medium's mppi preset has no steps of its own
    assert load_config(["maze=medium", "planner=mppi", "eval.sampling_steps=16"]) \
        .eval.cold_steps(32) == 16
    assert load_config(["maze=medium", "planner=paper"]).eval.cold_steps(256) == 32  # cpu's
    with pytest.raises(ConfigError, match=r"eval\.planner\.sampling_steps: must be >= 1"):
        load_config(["planner=mppi", "eval.planner.sampling_steps=0"])
    # the U-Maze vdiff preset plans at 8 cold steps; a grid row asking for 32 through eval.*
    # would silently get 8, so it is refused, and set: {sampling_steps: ...} is what works
    assert load_config(["planner=vdiff"]).eval.cold_steps(32) == 8
    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: ok, preset: vdiff, set: {sampling_steps: 32}}\n"
        "  - {label: bad, preset: vdiff, eval: {sampling_steps: 32}}\n")
    with pytest.raises(ConfigError, match=r"g.yaml row 1 \(bad\): eval.sampling_steps=32 under "
                                          r"a planner with its own eval.planner.sampling_steps=8"):
        load_grid("g", root=tmp_path, maze="umaze")
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: ok, preset: vdiff, set: {sampling_steps: 32}}\n")
    (ok,) = load_grid("g", root=tmp_path, maze="umaze")
    assert ok.planner.sampling_steps == 32 and ok.eval_config(ok.planner).cold_steps(32) == 32
