"""One table object, written as Markdown, CSV or aligned text.

A :class:`Table` is a tuple of :class:`Column` and rows of plain values (str, int, float
or None). The same object gives:

- :meth:`Table.to_csv`: a header of column keys, then every value exactly (a float as its
  ``repr``, so it reads back bit for bit; None as an empty cell);
- :meth:`Table.to_markdown`: a header of column labels, values rounded for reading
  (``Column.digits`` significant digits; None and NaN as ``n/a``);
- :meth:`Table.to_text`: the Markdown cells aligned for a terminal.

:func:`read_csv` and :func:`read_markdown` read the two forms back (the tests' round
trip).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Literal

Value = str | int | float | None


@dataclass(frozen=True)
class Column:
    """One column: its CSV key, its displayed label and how its values are shown.

    Attributes
    ----------
    key : str
        The CSV header.
    label : str
        The Markdown and text header (default: the key).
    digits : int
        Significant digits of a float in Markdown and text.
    align : {"left", "right"}
        Alignment in Markdown (``---`` or ``---:``) and text.
    """

    key: str
    label: str = ""
    digits: int = 4
    align: Literal["left", "right"] = "left"

    @property
    def header(self) -> str:
        """The label, or the key when no label was given."""
        return self.label or self.key

    def show(self, value: Value) -> str:
        """A value as a Markdown or text cell."""
        if value is None or (isinstance(value, float) and not math.isfinite(value)):
            return "n/a"
        if isinstance(value, float):
            return f"{value:.{self.digits}g}"
        return str(value)


@dataclass(frozen=True)
class Table:
    """Columns and rows of plain values; see the module docstring for its three forms."""

    columns: tuple[Column, ...]
    rows: tuple[tuple[Value, ...], ...]

    def __post_init__(self) -> None:
        for row in self.rows:
            if len(row) != len(self.columns):
                raise ValueError(f"a row has {len(row)} cells for {len(self.columns)} columns")

    @classmethod
    def build(cls, columns: Iterable[Column | str], rows: Iterable[Sequence[Value]]) -> Table:
        """A table from columns (a bare string is a column of that key) and row sequences."""
        cols = tuple(c if isinstance(c, Column) else Column(c) for c in columns)
        return cls(cols, tuple(tuple(r) for r in rows))

    @property
    def keys(self) -> tuple[str, ...]:
        """The CSV keys of the columns."""
        return tuple(c.key for c in self.columns)

    def cells(self) -> list[list[str]]:
        """The rows as displayed strings (Markdown and text)."""
        return [[c.show(v) for c, v in zip(self.columns, r, strict=True)] for r in self.rows]

    def to_markdown(self) -> str:
        """The table in Markdown, one line per row, ending with a newline."""
        rule = {"left": "---", "right": "---:"}
        lines = [
            "| " + " | ".join(c.header for c in self.columns) + " |",
            "|" + "|".join(rule[c.align] for c in self.columns) + "|",
        ]
        lines += ["| " + " | ".join(row) + " |" for row in self.cells()]
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        """The table as CSV: keys, then exact values (float ``repr``; None empty)."""
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow(self.keys)
        for row in self.rows:
            writer.writerow(
                ["" if v is None else repr(v) if isinstance(v, float) else v for v in row]
            )
        return buf.getvalue()

    def to_text(self, title: str = "") -> str:
        """The displayed cells aligned in columns for a terminal, under ``title``."""
        body = self.cells()
        heads = [c.header for c in self.columns]
        widths = [max([len(h)] + [len(r[k]) for r in body]) for k, h in enumerate(heads)]

        def line(cells: Sequence[str]) -> str:
            return " ".join(
                s.rjust(w) if c.align == "right" else s.ljust(w)
                for c, s, w in zip(self.columns, cells, widths, strict=True)
            ).rstrip()

        head = line(heads)
        lines = ([title] if title else []) + [head, "-" * len(head)]
        lines += [line(r) for r in body]
        return "\n".join(lines) + "\n"


def read_csv(text: str) -> Table:
    """Read :meth:`Table.to_csv` back: an empty cell is None, numbers become int or float."""
    reader = csv.reader(io.StringIO(text))
    keys = next(reader)
    return Table.build(keys, ([_parse(x) for x in row] for row in reader))


def read_markdown(text: str) -> tuple[list[str], list[list[str]]]:
    """The header and the cells of a Markdown table written by :meth:`Table.to_markdown`."""
    lines = [ln for ln in text.splitlines() if ln.startswith("|")]

    def split(ln: str) -> list[str]:
        return [cell.strip() for cell in ln.strip().strip("|").split("|")]

    return split(lines[0]), [split(ln) for ln in lines[2:]]


def _parse(cell: str) -> Value:
    if cell == "":
        return None
    for kind in (int, float):
        try:
            return kind(cell)
        except ValueError:
            pass
    return cell
