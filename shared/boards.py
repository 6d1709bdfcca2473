"""The rig's boards: their memory maps and the trajectory table's rows. What each board
holds, and who writes and reads each part, is the ports' table (shared/ports.py;
docs/rig.md, "Boards" shows it)."""

from __future__ import annotations

import numpy as np

from shared import ports
from shared.board import Part
from shared.ports import PROCESSORS, TABLE_ROW

__all__ = ["PROCESSORS", "TABLE_ROW", "layouts", "rows_to_table", "table_to_rows"]


def layouts(table_rows: int) -> dict[str, tuple[Part, ...]]:
    """Board name -> its parts, for a run whose table has table_rows rows (the ports'
    table, shared/ports.py, is the one declaration)."""
    return ports.layouts(table_rows)


def table_to_rows(table: dict) -> np.ndarray:
    rows = np.zeros(table["phase"].size, TABLE_ROW)
    for k in ("q", "qd", "qdd", "phase", "contact_force", "surf"):
        rows[k] = table[k]
    return rows


def rows_to_table(rows: np.ndarray, period: float, cycles: int) -> dict:
    """The servo's table from the downloaded rows (one task cycle, repeated `cycles`
    times by the run)."""
    t = {k: rows[k].copy() for k in ("q", "qd", "qdd", "contact_force", "surf")}
    t["phase"] = rows["phase"].astype(np.int8)
    t["period"] = period
    t["cycles"] = cycles
    return t
