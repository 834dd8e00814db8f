"""What a benchmark prints: its numbers as JSON (``--json``) or one aligned line each."""

from __future__ import annotations

import json


def print_report(out: dict, as_json: bool) -> int:
    """Print ``out`` and return the exit code 0."""
    if as_json:
        print(json.dumps(out, indent=2))
    else:
        width = max(len(k) for k in out)
        for k, v in out.items():
            print(f"{k:>{width}}: {v}")
    return 0
