"""eval.planner: the schema's names match the registries; presets compose; bad values fail
in one line naming the key."""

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
    mppi = load_config(["planner=mppi", "eval.planner.k=4"]).eval.planner
    assert (mppi.name, mppi.scorer, mppi.replan, mppi.k) == ("mppi", "model", "receding", 4)
    assert mppi.keep_previous and 0 < mppi.warm_start < 1
    assert mppi.arrival_fractions == [1.0, 0.75, 0.5, 0.25]  # candidates that arrive early


@pytest.mark.parametrize("override", ["eval.planner.k=0", "eval.planner.scorer=oracle",
                                      "eval.planner.temperature=-1", "eval.planner.replan=often",
                                      "eval.planner.warm_start=1.5", "eval.planner.replan_every=0"])
def test_bad_values_name_the_key(override):
    with pytest.raises(ConfigError, match=override.split("=")[0].replace(".", r"\.")):
        load_config([override])
