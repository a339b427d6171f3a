"""Figures the fault tests measure, collected for docs/fault_table.md (benchmarks/fault_table.py).

`record(row, **figures)` appends one JSON line to the file named by $PBN_FAULT_FIGURES (nothing
when it is unset): the tests assert the bounds, the script reruns them and renders what they
measured, so the documented figures are always what the code gives.
"""

from __future__ import annotations

import json
import os


def record(row: str, **figures) -> None:
    path = os.environ.get("PBN_FAULT_FIGURES")
    if path:
        with open(path, "a", encoding="utf-8") as f:
            f.write(json.dumps({"row": row, **figures}) + "\n")
