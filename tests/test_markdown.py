"""The one markdown-table renderer every page uses."""

from vdiff import markdown


def test_a_table_is_its_header_rule_and_rows():
    assert markdown.table(["maze", "score", "note"], [["umaze", 1.25, ""], ["large", "—", "x"]]) == [
        "| maze | score | note |", "|---|---|---|", "| umaze | 1.25 | |", "| large | — | x |"]
    assert markdown.table(["a"]) == ["| a |", "|---|"]
    assert markdown.row([0, None, ""]) == "| 0 | None | |"
