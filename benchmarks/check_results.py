"""Recompute the figures a results folder's README states from its committed metrics.

A folder lists its stated figures in ``claims.json``: each claim names a run (a subfolder with
``metrics.jsonl`` or ``metrics.jsonl.gz``, or a path relative to ``results/``), a metric, a log step
(``last`` for the run's last), a statistic over the seeds (``mean``, ``std``, ``min``, ``max``, or
``seed:I`` for one seed), in a run of several methods or success-probability ranges the ``method``
or ``range`` its rows are of, and the value as the README writes it, with its decimals. The check
passes when every value rounds to what is written. Prints one line per claim that does not, and
exits 1 if any.

    python benchmarks/check_results.py results/h200_2026-12-21_curriculum
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

from arl_jax.run.metrics_file import parse_rows, read_lines

RESULTS = Path(__file__).resolve().parents[1] / "results"


def run_rows(folder: Path, run: str) -> list[dict]:
    for base in (folder / run, RESULTS / run):
        for name in ("metrics.jsonl", "metrics.jsonl.gz"):
            if (base / name).is_file():
                return parse_rows(base / name, read_lines(base / name)[0])
    raise FileNotFoundError(f"{run}: no metrics.jsonl(.gz) under {folder} or {RESULTS}")


def value_of(rows: list[dict], claim: dict) -> float:
    step = max(r["step"] for r in rows) if claim["step"] == "last" else int(claim["step"])
    at = {
        r["seed"]: r[claim["metric"]]
        for r in rows
        if r["step"] == step
        and r.get(claim["metric"]) is not None
        and all(r.get(k, claim.get(k)) == claim.get(k, r.get(k)) for k in ("method", "range"))
    }
    if not at:
        raise KeyError(f"no {claim['metric']} at step {step}")
    stat = claim.get("stat", "mean")
    if stat.startswith("seed:"):
        return float(at[int(stat.split(":")[1])])
    return float(getattr(np, stat)(list(at.values())))


def check(folder: Path) -> list[str]:
    """What does not match, one line each (empty: every claim holds)."""
    claims = json.loads((folder / "claims.json").read_text())
    cache: dict[str, list[dict]] = {}
    wrong = []
    for claim in claims:
        rows = cache.setdefault(claim["run"], run_rows(folder, claim["run"]))
        got = value_of(rows, claim)
        digits = claim.get("digits", 2)
        if round(got, digits) != round(float(claim["value"]), digits):
            which = "".join(f" {claim[k]}" for k in ("method", "range") if k in claim)
            wrong.append(
                f"{claim['run']}{which} {claim['metric']}"
                f" {claim.get('stat', 'mean')} at {claim['step']}: "
                f"the README says {claim['value']}, the metrics give {got:.{digits}f}"
            )
    return wrong


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("folders", nargs="+", type=Path)
    args = p.parse_args(argv)
    failed = False
    for folder in args.folders:
        wrong = check(folder)
        print(f"{folder}: {'every claim holds' if not wrong else f'{len(wrong)} claims do not hold'}")
        for line in wrong:
            print(f"  {line}")
        failed |= bool(wrong)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
