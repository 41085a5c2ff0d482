"""eval.planner: the schema's names match the registries; presets compose; bad values fail
in one line naming the key."""

from dataclasses import replace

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
    assert (paper.scorer, paper.combine, paper.replan) == ("sim", "mean", "anchored")
    # the seed paper's code: 16 candidates, exp(normalized score / 4), H - 1 step rollouts
    assert (paper.k, paper.temperature, paper.score, paper.rollout) == (16, 4.0, "normalized",
                                                                        "horizon")
    assert paper.rollout_from == "current" and paper.num_segments == 4  # our correction
    mppi = load_config(["planner=mppi", "eval.planner.k=4"]).eval.planner
    assert (mppi.name, mppi.scorer, mppi.replan, mppi.k) == ("mppi", "model", "receding", 4)
    assert mppi.keep_previous and 0 < mppi.warm_start < 1
    assert mppi.arrival_fractions == [1.0, 0.75, 0.5, 0.25]  # candidates that arrive early


@pytest.mark.parametrize("override", ["eval.planner.k=0", "eval.planner.scorer=oracle",
                                      "eval.planner.temperature=-1", "eval.planner.replan=often",
                                      "eval.planner.warm_start=1.5", "eval.planner.replan_every=0",
                                      "eval.planner.score=raw", "eval.planner.rollout=forever",
                                      "eval.planner.rollout_from=middle"])
def test_bad_values_name_the_key(override):
    with pytest.raises(ConfigError, match=override.split("=")[0].replace(".", r"\.")):
        load_config([override])


def test_arrival_fractions_are_checked_and_a_grid_error_names_its_row(tmp_path):
    from vdiff.compare import load_grid

    mppi = load_config(["planner=mppi"]).eval.planner
    for bad in ([], [0.0, 1.0], [1.5], 0.5, ["a"]):
        with pytest.raises(ConfigError, match="eval.planner.arrival_fractions"):
            replace(mppi, arrival_fractions=bad).validate()
    with pytest.raises(ConfigError, match="eval.planner.combine: mean averages"):
        replace(mppi, combine="mean").validate()
    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: ok, preset: mppi, set: {arrival_fractions: [1, 0.5]}}\n"
        "  - {label: bad, preset: mppi, set: {arrival_fractions: 0.5}}\n")
    with pytest.raises(ConfigError, match=r"g.yaml row 1 \(bad\): eval.planner.arrival_fractions"):
        load_grid("g", root=tmp_path)
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: ints, preset: mppi, set: {arrival_fractions: [1, 0.5]}}\n"
        "  - {label: floats, preset: mppi, set: {arrival_fractions: [1.0, 0.5]}}\n")
    ints, floats = load_grid("g", root=tmp_path)
    assert ints.key == floats.key  # one setting, one result file


def test_a_grid_row_is_the_planner_vdiff_eval_composes_from_the_same_words(tmp_path):
    from vdiff.compare import load_grid
    from vdiff.planning.build import RELEASED_DYNAMICS as DYNAMICS

    (tmp_path / "compare").mkdir()
    (tmp_path / "compare" / "g.yaml").write_text(
        "rows:\n  - {label: l, preset: mppi, set: {scorer: learned, dynamics: '{dynamics}', "
        "contact: smooth, contact_level: 0.1, replan_every: null, arrival_fractions: [1, 0.5]}}\n")
    (row,) = load_grid("g", root=tmp_path)
    words = ["planner=mppi", "eval.planner.scorer=learned", 'eval.planner.dynamics="{dynamics}"',
             "eval.planner.contact=smooth", "eval.planner.contact_level=0.1",
             "eval.planner.replan_every=null", "eval.planner.arrival_fractions=[1,0.5]"]
    assert row.planner == load_config(words).eval.planner
    assert row.planner.dynamics == DYNAMICS and row.planner.replan_every is None
    medium = row.for_model("cpu", "medium", releases="rel")
    assert medium.dynamics == "rel/cpu/medium/dynamics/seed0.safetensors"
    assert replace(medium, dynamics=DYNAMICS) == row.planner  # nothing else changes


def test_rollout_settings_need_a_scorer_that_rolls_out():
    """score / rollout / rollout_from apply to the model and sim scorers; the plan scorer
    neither rolls out nor returns a return."""
    for override in ("eval.planner.score=normalized", "eval.planner.rollout=horizon",
                     "eval.planner.rollout_from=start"):
        with pytest.raises(ConfigError, match=override.split("=")[0].replace(".", r"\.")
                           + ": applies to the scorers"):
            load_config(["planner=mppi", "eval.planner.scorer=plan", override])
        assert load_config(["planner=mppi", override]).eval.planner.scorer == "model"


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
