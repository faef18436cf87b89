"""Tables of results as pandas DataFrames, in markdown and CSV.

Every table tkoop writes (a run's tracking, k-step and iteration tables, a suite's summary,
Table 1, the comparisons) is a :class:`pandas.DataFrame` whose cells are what the reader
sees: formatted strings keep their digits (``"181.6 [172.7, 190.4]"``), numbers are
written as they are. :func:`to_markdown` renders one as a GitHub table; :func:`write_table`
writes a table's ``.md`` (title, note, table) and ``.csv`` beside each other, atomically.
"""

from __future__ import annotations

import pathlib
from collections.abc import Sequence
from typing import Any

import pandas as pd

from tkoop.atomic import atomic_open, write_text_atomic


def frame(header: Sequence[str], lines: Sequence[Sequence[Any]]) -> pd.DataFrame:
    """A table of ``lines`` under ``header`` (column names may repeat)."""
    return pd.DataFrame([list(line) for line in lines], columns=list(header))


def _cells(table: pd.DataFrame) -> pd.DataFrame:
    """Every cell as the text it reads as: None is blank, numbers print as Python does."""
    return table.map(lambda v: "" if v is None else str(v))


def to_markdown(table: pd.DataFrame) -> str:
    """``table`` as a GitHub (pipe) markdown table, cells as given (no number parsing)."""
    if table.empty:  # tabulate needs a row to lay out; the header alone then
        return "| " + " | ".join(map(str, table.columns)) + " |\n|" + "---|" * table.shape[1]
    return _cells(table).to_markdown(index=False, tablefmt="pipe", disable_numparse=True)


def write_csv(table: pd.DataFrame, path: pathlib.Path) -> None:
    """``table`` as CSV (RFC 4180 line ends, None blank, NaN as ``nan``), atomically."""
    with atomic_open(path, "w", newline="") as handle:
        table.map(lambda v: "" if v is None else v).to_csv(handle, index=False, na_rep="nan",
                                                                lineterminator="\r\n")


def write_table(table: pd.DataFrame, out_stem: pathlib.Path, title: str = "",
                note: str = "", csv_table: pd.DataFrame | None = None) -> None:
    """``<out_stem>.md`` (``title``, ``note``, the markdown of ``table``) and
    ``<out_stem>.csv`` (``csv_table``, default ``table``: e.g. the values and interval
    bounds as numbers where the markdown shows ``value [low, high]``)."""
    out_stem = pathlib.Path(out_stem)
    write_csv(table if csv_table is None else csv_table, out_stem.with_suffix(".csv"))
    parts = [p for p in (title, note, to_markdown(table)) if p]
    write_text_atomic(out_stem.with_suffix(".md"), "\n\n".join(parts) + "\n")
