"""metrics.jsonl: one JSON row per (log step, seed), appended one log step at a time.

A row is whole once its newline is written, so a kill or a full disk in the middle of a write can
leave only a last line without one (torn). Readers take the whole lines and report the torn one.
"""

from __future__ import annotations

import gzip
import json
import os
from pathlib import Path


def read_lines(path: Path) -> tuple[list[str], str]:
    """The file's whole, non-empty lines, and its torn last line ('' if none); a ``.gz`` file is
    read through gzip (metrics committed with a result)."""
    if not path.exists():
        text = ""
    elif path.suffix == ".gz":
        text = gzip.decompress(path.read_bytes()).decode()
    else:
        text = path.read_text()
    lines = text.split("\n")
    torn = lines.pop()  # what follows the last newline: '' for a whole file
    return [line for line in lines if line.strip()], torn


def parse_rows(path: Path, lines: list[str]) -> list[dict]:
    """The rows of ``lines`` (:func:`read_lines` of ``path``); ValueError naming the file and the
    line if one is not JSON (a damaged file)."""
    rows = []
    for number, line in enumerate(lines, 1):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError:
            raise ValueError(
                f"{path}: line {number} is not a JSON row (damaged); remove or repair that line"
            ) from None
    return rows


def append_rows(path: Path, rows: list[dict]) -> None:
    """Append ``rows`` in one write, flushed to disk before returning."""
    with open(path, "a") as f:
        f.write("".join(json.dumps(row) + "\n" for row in rows))
        f.flush()
        os.fsync(f.fileno())
