"""A run directory's files besides checkpoints: config.json, the curriculum grid, metrics.jsonl's
rows kept on resume."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

from arl_jax import metrics_file
from arl_jax.config import ConfigError


class RunDirectory:
    """The folder a run writes (see the README's table of its files)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.metrics = self.path / "metrics.jsonl"
        self.grid = self.path / "curriculum_grid"

    def ensure_writable(self) -> None:
        """Create the folder and check that files can be written in it: before anything compiles."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = self.path / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise ConfigError(f"cannot write the run directory {self.path}: {e.strerror or e}") from None

    def refuse_existing_run(self) -> None:
        if self.metrics.exists() and self.metrics.stat().st_size:
            raise ConfigError(
                f"{self.path} already holds a run (metrics.jsonl); choose another --out or --resume it"
            )

    def write_meta(self, meta: dict, grid: dict) -> None:
        """config.json, and the probe grid the curriculum figures are drawn on."""
        (self.path / "config.json").write_text(json.dumps(meta, indent=2))
        self.grid.mkdir(exist_ok=True)
        np.savez(self.grid / "grid.npz", **grid)

    def save_grid_probs(self, step: int, probs: np.ndarray) -> None:
        np.save(self.grid / f"step_{step:010d}.npy", probs.astype(np.float16))

    def truncate_rows(self, after_step: int) -> None:
        """Drop metric rows logged after ``after_step`` (written after the checkpoint a run resumes
        from) and the rows a stop wrote (the resumed run logs that interval in full at its next log
        step); a torn last line is dropped with a warning."""
        if not self.metrics.exists():
            return
        lines, torn = metrics_file.read_lines(self.metrics)
        if torn:
            print(
                f"{self.metrics}: dropped a torn last line ({len(torn)} bytes, cut off mid-write)",
                file=sys.stderr,
            )
        kept = [
            line
            for line in lines
            if (row := json.loads(line))["step"] <= after_step and not row.get("stopped")
        ]
        self.metrics.write_text("".join(line + "\n" for line in kept))
