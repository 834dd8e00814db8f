"""Append-only JSON-lines journals of finished rows (sweeps, Pareto fronts), safe to resume.

Every row is written as one line and flushed to disk before the next; a run that is killed
mid-write leaves at most a torn last line. :func:`open_journal` cuts such a tail off
before anything is appended, so a resumed run never glues a new row onto a torn one.
"""

from __future__ import annotations

import json
import os
from pathlib import Path


def read_rows(path: Path) -> dict:
    """Finished rows by key (the last row of a key wins); a torn or invalid line is skipped; a
    row of a journal written by 0.2 and before has its keys renamed (``objective_dW_N`` -> ``objective``)."""
    from damper_casadi.fit.result import old_result_keys

    rows = {}
    if not path.exists():
        return rows
    for line in path.read_text().splitlines():
        try:
            r = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(r, dict) and "key" in r:
            rows[r["key"]] = old_result_keys(r)
    return rows


def repair(path: Path) -> int:
    """Cut a torn tail (bytes after the last newline, or a last line that is not JSON);
    returns the number of bytes removed."""
    if not path.exists():
        return 0
    data = path.read_bytes()
    keep = len(data)
    if data and not data.endswith(b"\n"):
        keep = data.rfind(b"\n") + 1
    else:
        lines = data[:keep].splitlines(keepends=True)
        if lines:
            try:
                json.loads(lines[-1])
            except (json.JSONDecodeError, UnicodeDecodeError):
                keep -= len(lines[-1])
    if keep < len(data):
        with open(path, "r+b") as f:
            f.truncate(keep)
    return len(data) - keep


def append(path: Path, row: dict) -> None:
    """Append one row as a line and make it durable."""
    with open(path, "a") as f:
        f.write(json.dumps(row, default=float) + "\n")
        f.flush()
        os.fsync(f.fileno())
