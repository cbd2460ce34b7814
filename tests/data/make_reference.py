"""Write ``reference.json``: what the suite cases and the small gap map gave before the move.

Inputs are a ``compare --json`` of ``problems/table1.toml problems/random20.toml`` and the
``results.csv`` of ``sweep sweeps/gap_map_small.toml``, both produced by the code being
refactored. Run from the repository root::

    python tests/data/make_reference.py COMPARE.json RESULTS.csv
"""

from __future__ import annotations

import csv
import json
import sys
from pathlib import Path


def _case(c: dict) -> dict:
    fb, di, op = c["feedback"], c["direct"], c["optimal"]
    return {
        "name": c["problem"]["name"],
        "feedback": {
            "tf": fb["tf"],
            "switch_times": fb["switch_times"],
            "pmp_satisfied": fb["pmp"]["satisfied"],
        },
        "direct": {"tf": di["tf"], "success": di["success"]},
        "optimal": {
            "tf": op["tf"],
            "switch_times": op["switch_times"],
            "signature": op["signature"],
            "status": op["status"],
            "verdict": op["second_order"]["verdict"] if op["second_order"] else None,
            "pmp_satisfied": op["pmp"]["satisfied"] if op["pmp"] else None,
        },
    }


def main(compare_json: str, results_csv: str) -> None:
    cases = [_case(c) for c in json.loads(Path(compare_json).read_text())["cases"]]
    with open(results_csv, newline="") as fh:
        rows = sorted(csv.DictReader(fh), key=lambda r: int(r["index"]))
    keep = ("tf_feedback", "switches_feedback", "tf_optimal", "switches_optimal", "gap_percent")
    points = [
        {"index": int(r["index"]), "status": r["status"], "second_order": r["second_order"]}
        | {k: float(r[k]) for k in keep}
        for r in rows
    ]
    out = Path(__file__).with_name("reference.json")
    out.write_text(json.dumps({"cases": cases, "gap_map_small": points}, indent=1) + "\n")
    print(f"{out}: {len(cases)} cases, {len(points)} sweep points")


if __name__ == "__main__":
    main(*sys.argv[1:3])
