"""The results of a sweep: one Parquet row per run, written as runs finish, so a sweep can be
interrupted and resumed.

Layout of ``--out DIR``::

    DIR/parts/<first run_id>.parquet    one file per finished batch, written atomically
    DIR/results.parquet                 all rows (rebuilt from the parts at the end)
    DIR/logs/<run_id>.<ext>             session logs (failed runs by default)
    DIR/report.html, DIR/*.png          the report

A part is written to a temporary name and renamed, so a killed sweep leaves only whole parts;
re-running the same sweep into the same folder skips every run whose ``run_id`` is in them.
"""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from hapto_sim.exceptions import InvalidInput

#: Columns every row has besides the inputs (see :meth:`~hapto_sim.sweep.expand.Run.inputs`).
OUTCOME_COLUMNS = (
    "task",
    "completed",
    "failure_reason",
    "error",
    "duration",
    "score_total",
    "max_path_deviation",
    "max_haptic_force",
    "valve_saturation_time",
    "wall_time",
    "cpu_time",
    "log",
)


def _pa() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise InvalidInput(
            "sweeps need pyarrow: pip install -e '.[sweep]' (or pip install pyarrow)"
        ) from None
    return pa, pq


def _table(rows: Sequence[Mapping[str, Any]]) -> Any:
    pa, _ = _pa()
    columns: dict[str, None] = {}
    for r in rows:
        columns.update(dict.fromkeys(r))
    return pa.Table.from_pylist([{c: r.get(c) for c in columns} for r in rows])


class ResultStore:
    """The rows of one sweep's ``--out`` folder."""

    def __init__(self, out_dir: str | Path) -> None:
        self.dir = Path(out_dir)
        self.parts = self.dir / "parts"
        try:
            self.parts.mkdir(parents=True, exist_ok=True)
            probe = self.parts / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise InvalidInput(f"--out {self.dir}: cannot write there ({exc.strerror})") from None
        self.logs = self.dir / "logs"

    def rows(self) -> list[dict[str, Any]]:
        """Every finished row (later parts win for a repeated run_id)."""
        _, pq = _pa()
        rows: dict[str, dict[str, Any]] = {}
        for part in sorted(self.parts.glob("*.parquet")):
            try:
                table = pq.read_table(part)
            except Exception as exc:  # a torn or foreign file: skip it, say so
                print(f"warning: skipping unreadable results part {part}: {exc}")
                continue
            for r in table.to_pylist():
                rows[str(r["run_id"])] = r
        return list(rows.values())

    def done(self) -> set[str]:
        """The run_ids already finished."""
        return {str(r["run_id"]) for r in self.rows()}

    def add(self, rows: Sequence[Mapping[str, Any]]) -> None:
        """Write one batch's rows as a part (atomically)."""
        if not rows:
            return
        _, pq = _pa()
        name = f"{rows[0]['run_id']}-{len(rows)}.parquet"
        tmp = self.parts / f".{name}.tmp"
        pq.write_table(_table(rows), tmp)
        os.replace(tmp, self.parts / name)

    def consolidate(self, order: Iterable[str] | None = None) -> Path:
        """Write ``results.parquet`` with every row (in ``order`` of run_id when given)."""
        _, pq = _pa()
        rows = self.rows()
        if order is not None:
            rank = {rid: i for i, rid in enumerate(order)}
            rows.sort(key=lambda r: rank.get(str(r["run_id"]), len(rank)))
        path = self.dir / "results.parquet"
        tmp = self.dir / ".results.parquet.tmp"
        pq.write_table(_table(rows), tmp)
        os.replace(tmp, path)
        return path
