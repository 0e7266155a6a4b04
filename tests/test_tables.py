"""One table object, three forms: CSV reads back exactly, Markdown reads back as displayed."""

from __future__ import annotations

import math

import pytest

from robosmc.tables import Column, Table, read_csv, read_markdown

VALUES = (0.1 + 0.2, 1 / 3, 1e-300, 123456789.0, -2.5e-7)


def _table() -> Table:
    cols = [Column("law"), Column("joint", align="right"), Column("x", "x [rad]", digits=3)]
    cols.append(Column("y", "y [N m]"))
    rows = [["ctc", j, v, None if j % 2 else -v] for j, v in enumerate(VALUES, start=1)]
    return Table.build(cols, rows)


def test_csv_round_trip_is_exact():
    t = _table()
    back = read_csv(t.to_csv())
    assert back.keys == t.keys
    assert back.rows == t.rows  # floats bit for bit, ints stay ints, None stays None
    assert t.to_csv().splitlines()[0] == "law,joint,x,y"


def test_markdown_round_trip_gives_the_displayed_cells():
    t = _table()
    head, body = read_markdown(t.to_markdown())
    assert head == [c.header for c in t.columns] == ["law", "joint", "x [rad]", "y [N m]"]
    assert body == t.cells()
    for row, shown in zip(t.rows, body, strict=True):
        assert shown[2] == f"{row[2]:.3g}"
        assert float(shown[2]) == pytest.approx(row[2], rel=5e-3)
        assert shown[3] == ("n/a" if row[3] is None else f"{row[3]:.4g}")
    rule = t.to_markdown().splitlines()[1]
    assert rule == "|---|---:|---|---|"


def test_text_aligns_every_line_to_the_same_columns():
    t = _table()
    lines = t.to_text("title").splitlines()
    assert lines[0] == "title"
    assert set(lines[2]) == {"-"} and len(lines[2]) == len(lines[1])
    # "joint" is right-aligned: every cell ends where its header ends
    end = lines[1].index("joint") + len("joint")
    for line, cells in zip(lines[3:], t.cells(), strict=True):
        assert line[:end].endswith(" " + cells[1])
        assert line.startswith(cells[0])


def test_non_finite_values():
    t = Table.build(["a"], [[math.nan], [math.inf], [None]])
    assert [r[0] for r in t.cells()] == ["n/a"] * 3
    back = read_csv(t.to_csv()).rows
    assert math.isnan(back[0][0]) and back[1][0] == math.inf and back[2][0] is None


def test_rows_must_match_the_columns():
    with pytest.raises(ValueError, match="2 cells for 1 columns"):
        Table.build(["a"], [[1, 2]])
