"""The table's columns are data (conf/table/paper.yaml), validated in one line per mistake."""

from __future__ import annotations

import re
import shutil
from pathlib import Path

import pytest

from vdiff.config.schema import ConfigError
from vdiff.config.table import load_table

ROOT = Path(__file__).resolve().parents[2]


def test_the_papers_table_in_its_order_with_its_scores():
    table = load_table("paper")
    assert [c.key for c in table.columns] == [
        "mppi", "cql", "iql", "diffuser", "vd", "vd_eta05", "vd_mppi", "vd_mppi_model",
        "vd_mppi_learned", "arrive", "vdiff"]
    assert table.column("vdiff").depends == "arrive" and table.column("vdiff").knows == "none"
    vd_mppi = table.column("vd_mppi")
    assert vd_mppi.paper == {"umaze": 1.379, "medium": 1.391, "large": None}  # none for Large
    assert vd_mppi.depends == "vd" and vd_mppi.evaluate == ("planner=paper",)
    assert vd_mppi.heading == "VD+MPPI+Replan †" and vd_mppi.knows == "simulator"
    assert table.column("iql").is_baseline and table.column("iql").paper["large"] == 0.586
    assert table.column("vd").paper_average == 1.272 and table.mazes["umaze"] == "U-Maze"
    # the columns of our planners name their presets (conf/planner/), which hold what they
    # set per maze (tests/config/test_presets.py)
    assert table.column("vdiff").evaluate == ("planner=vdiff",)
    assert table.column("vd_mppi_learned").evaluate == ("planner=learned",)


@pytest.mark.parametrize("edit, says", [
    (("knows: simulator,", "knows: oracle,"), "columns[0].knows: must be one of"),
    (("knows: simulator,", "knows: none,"), "columns[0].knows: mppi knows 'simulator'"),
    (("paper: {umaze: 0.057", "paper: {maze9: 0.057"), "columns[1].paper.maze9: not a maze"),
    (("depends: vd, paper: {umaze: 1.355", "depends: vdd, paper: {umaze: 1.355"),
     "column vd_eta05 depends on 'vdd', not a column"),
    (("{key: cql, label: CQL,", "{key: cql, label: CQL, colour: red,"), "columns[1].colour: not a column field"),
    # a maze's settings are the preset's (per_maze), not the column's
    (("evaluate: [planner=vdiff],", "evaluate: [planner=vdiff], evaluate_on: {medium: []},"),
     "columns[10].evaluate_on: not a column field"),
])
def test_a_mistake_in_the_table_is_one_line_naming_the_field(tmp_path, edit, says):
    conf = tmp_path / "conf"
    shutil.copytree(ROOT / "conf", conf)
    path = conf / "table" / "paper.yaml"
    text = path.read_text()
    assert edit[0] in text
    path.write_text(text.replace(edit[0], edit[1], 1))
    with pytest.raises(ConfigError, match=re.escape(says)) as err:
        load_table("paper", root=conf)
    assert "\n" not in str(err.value)


def test_every_columns_knows_is_what_its_planner_reads_on_every_maze():
    """Every column's declared ``knows`` is the label of what its planner reads, computed
    from its parts (``planning.build.declared_reads``) maze by maze; a column declaring any
    other label is refused in one line, naming what its planner reads."""
    import dataclasses

    from vdiff.config.choices import Knowledge, names
    from vdiff.config.schema import MAZE_NAMES
    from vdiff.reproduce.cells import COLUMNS, Options, check_knows, resolve_cell

    for column in COLUMNS:
        for maze in MAZE_NAMES:
            cell = resolve_cell(column, maze, 0, Options())  # checks it
            if column.is_baseline:  # its registry entry's, checked when the table loads
                continue
            planner = (cell.evaluated or cell.cfg).eval.planner
            for other in set(names(Knowledge)) - {column.knows}:
                with pytest.raises(ConfigError, match=f"column {column.key} knows '{re.escape(other)}'"
                                   f", but its planner on {maze} reads .*task: action bound") as err:
                    check_knows(dataclasses.replace(column, knows=other), maze, planner)
                assert "\n" not in str(err.value)
