"""A run directory's files besides checkpoints: config.json, the curriculum grid, metrics.jsonl's
rows kept on resume."""

from __future__ import annotations

import datetime
import fcntl
import json
import os
import shutil
import sys
from pathlib import Path

import numpy as np

from arl_jax.config import ConfigError
from arl_jax.run import metrics_file
from arl_jax.run.paths import unwritable_folder


class RunDirectory:
    """The folder a run writes (see the README's table of its files)."""

    LOCK = "run.lock"

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.metrics = self.path / "metrics.jsonl"
        self.grid = self.path / "curriculum_grid"
        self._lock_file = None

    def lock(self) -> None:
        """Own the folder for as long as this process lives: an OS lock (flock) on ``run.lock``,
        which dies with the process, so a killed run leaves no stale lock. ConfigError naming the
        process that holds it if another one does; nothing in the folder is touched then."""
        f = open(self.path / self.LOCK, "a+")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            f.seek(0)
            holder = f.read().strip() or "another process"
            f.close()
            raise ConfigError(self._in_use(holder)) from None
        started = datetime.datetime.now().astimezone().isoformat(timespec="seconds")
        f.seek(0)
        f.truncate()
        f.write(f"process {os.getpid()} (started {started})\n")
        f.flush()
        self._lock_file = f  # held open: closing it would release the lock

    def _in_use(self, holder: str) -> str:
        return (
            f"{self.path} is in use by {holder}: a run directory belongs to one run at a time; "
            "wait for that run to end (or stop it) and then --resume it, or choose another --out"
        )

    def refuse_if_running(self) -> None:
        """ConfigError naming the process if a run holds the folder now."""
        if holder := self.running_holder():
            raise ConfigError(self._in_use(holder))

    def note_if_running(self) -> None:
        """For readers (evaluate, plot): one line on stderr if a run is still writing the folder."""
        if holder := self.running_holder():
            print(f"note: {self.path} is still being written by {holder}; read as it is now", file=sys.stderr)

    def unlock(self) -> None:
        if self._lock_file is not None:
            self._lock_file.close()
            self._lock_file = None

    def running_holder(self) -> str | None:
        """Who holds the folder's lock now (``process PID (started TIME)``), None if no process does."""
        path = self.path / self.LOCK
        if not path.is_file():
            return None
        with open(path) as f:
            try:
                fcntl.flock(f, fcntl.LOCK_SH | fcntl.LOCK_NB)
            except OSError:
                return f.read().strip() or "another process"
            fcntl.flock(f, fcntl.LOCK_UN)
        return None

    def check_writable(self) -> None:
        """ConfigError naming the cause if the folder cannot be made or written; creates nothing."""
        if problem := unwritable_folder(self.path):
            raise ConfigError(problem.replace("the folder", "the run directory", 1))

    def create(self) -> set[str] | None:
        """Make the folder (before anything compiles); returns the names already in it, None if it is
        new, for :meth:`remove_new`."""
        existing = {p.name for p in self.path.iterdir()} if self.path.is_dir() else None
        try:
            self.path.mkdir(parents=True, exist_ok=True)
            probe = self.path / ".write-test"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as e:
            raise ConfigError(f"cannot write the run directory {self.path}: {e.strerror or e}") from None
        return existing

    def remove_new(self, existing: set[str] | None) -> None:
        """Remove what this run made: the whole folder if it was new, else the entries not in
        ``existing``."""
        if existing is None:
            shutil.rmtree(self.path, ignore_errors=True)
            return
        for entry in self.path.iterdir() if self.path.is_dir() else ():
            if entry.name not in existing:
                shutil.rmtree(entry, ignore_errors=True) if entry.is_dir() else entry.unlink(missing_ok=True)

    def snapshot(self) -> dict[str, bytes]:
        """The files a resume rewrites before it trains (its config, rows and lock), for
        :meth:`restore`: a resume stopped before training leaves the folder as it was."""
        names = ("config.json", "metrics.jsonl", self.LOCK)
        return {n: (self.path / n).read_bytes() for n in names if (self.path / n).is_file()}

    def restore(self, files: dict[str, bytes]) -> None:
        for name, content in files.items():
            (self.path / name).write_bytes(content)

    def checkpoint_steps(self) -> list[int]:
        """The steps of the folder's complete checkpoints (Orbax's step folders; a partial or set-aside
        one has another name)."""
        folder = self.path / "checkpoints"
        return [int(p.name) for p in folder.iterdir() if p.name.isdigit()] if folder.is_dir() else []

    def has_checkpoint(self) -> bool:
        return bool(self.checkpoint_steps())

    def check_rows(self) -> None:
        """ValueError naming the line where metrics.jsonl is damaged (a torn last line is not:
        a resume drops it); reads only."""
        if self.metrics.exists():
            metrics_file.parse_rows(self.metrics, metrics_file.read_lines(self.metrics)[0])

    def refuse_existing_run(self) -> None:
        """A folder holding a run is refused, unless that run never trained (no checkpoint, and no
        row after step 0: a run killed before its first chunk), which is started over."""
        if not (self.metrics.exists() and self.metrics.stat().st_size):
            return
        lines, _ = metrics_file.read_lines(self.metrics)
        rows = metrics_file.parse_rows(self.metrics, lines)
        if not self.has_checkpoint() and all(row["step"] == 0 for row in rows):
            self.metrics.unlink()
            return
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

    def truncate_rows(self, after_step: int) -> int:
        """Drop metric rows logged after ``after_step`` (written after the checkpoint a run resumes
        from) and the rows a stop wrote (the resumed run logs that interval in full at its next log
        step); a torn last line is dropped with a warning. Returns how many rows were dropped."""
        if not self.metrics.exists():
            return 0
        lines, torn = metrics_file.read_lines(self.metrics)
        if torn:
            print(
                f"{self.metrics}: dropped a torn last line ({len(torn)} bytes, cut off mid-write)",
                file=sys.stderr,
            )
        kept = [
            line
            for line, row in zip(lines, metrics_file.parse_rows(self.metrics, lines), strict=True)
            if row["step"] <= after_step and not row.get("stopped")
        ]
        self.metrics.write_text("".join(line + "\n" for line in kept))
        return len(lines) - len(kept)
