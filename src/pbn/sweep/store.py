"""runs.csv: one row per run, appended (and flushed) as runs finish, so an interrupted sweep
resumes; a row cut short by an interrupt is dropped on reopening. Rewritten atomically (temporary
file + os.replace) when it is opened or gains columns."""

from __future__ import annotations

import csv
import os
from pathlib import Path

DONE = ("ok", "failed", "invalid")


def _complete(r: dict) -> bool:
    """A row that was written whole (an interrupt leaves missing trailing fields)."""
    return bool(r.get("run_id")) and r.get("status") in DONE and None not in r.values() and None not in r


class RunsCsv:
    """runs.csv, appended one row at a time (flushed), resumable. `drop_failed`: run ids whose
    failed rows are dropped (rerun)."""

    def __init__(self, path: Path, columns: list[str], drop_failed: set[str] = frozenset()):
        self.path = path
        self.rows: list[dict] = []
        old_cols: list[str] = []
        if path.is_file() and path.stat().st_size > 0:
            with path.open(newline="") as f:
                rd = csv.DictReader(f)
                old_cols = list(rd.fieldnames or [])
                self.rows = [r for r in rd if _complete(r) and not (r["status"] != "ok" and r["run_id"] in drop_failed)]
        self.columns = old_cols + [c for c in columns if c not in old_cols]
        self._rewrite()

    def _rewrite(self) -> None:
        tmp = self.path.with_suffix(".csv.tmp")
        with tmp.open("w", newline="") as f:
            w = csv.DictWriter(f, self.columns, extrasaction="ignore", restval="")
            w.writeheader()
            w.writerows(self.rows)
        os.replace(tmp, self.path)
        self._f = self.path.open("a", newline="")
        self._w = csv.DictWriter(self._f, self.columns, extrasaction="ignore", restval="")

    def add(self, row: dict) -> None:
        row = {k: ("" if v is None else (repr(v) if isinstance(v, float) else v)) for k, v in row.items()}
        extra = [k for k in row if k not in self.columns]
        self.rows.append({k: str(v) for k, v in row.items()})
        if extra:
            self._f.close()
            self.columns += extra
            self._rewrite()
        else:
            self._w.writerow(row)
            self._f.flush()

    def close(self) -> None:
        self._f.close()
