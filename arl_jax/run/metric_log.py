"""The metric log of a run: training means accumulated between log steps, one metrics.jsonl row
per seed at each log step, the same scalars as TensorBoard events, and the running sums a
checkpoint keeps so that a resumed run's rows equal an uninterrupted run's."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from arl_jax.algorithm import sharding
from arl_jax.run import metrics_file


def _clean(value):
    value = float(value)
    return None if math.isnan(value) else value


class TensorBoard:
    """Scalar means over the seeds of each group (method and range), as TensorBoard event files in
    the run directory; tags are prefixed with the group's label where a program has several."""

    def __init__(self, run_dir: Path, labels: list[str]):
        from tensorboardX import SummaryWriter

        self.writer = SummaryWriter(str(run_dir))
        self.labels = labels

    def write(self, rows: list[dict], step: int) -> None:
        for index, label in enumerate(self.labels):
            group = [r for r in rows if r["group"] == index]
            prefix = f"{label}/" if len(self.labels) > 1 else ""
            for key in group[0]:
                values = [r[key] for r in group if isinstance(r.get(key), (int, float))]
                if values and key not in ("step", "seed", "group"):
                    self.writer.add_scalar(prefix + key, float(np.mean(values)), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class MetricLog:
    """Accumulates chunk metrics between log steps; writes rows to metrics.jsonl (and TensorBoard,
    where ``board`` is given)."""

    def __init__(self, path: Path, board: TensorBoard | None = None):
        self.path = path
        self.board = board
        self.sums: dict[str, np.ndarray] = {}
        self.counts: dict[str, np.ndarray] = {}

    def add(self, reduced: dict) -> None:
        """A chunk's per-seed sums and counts (``host.reduce_chunk``)."""
        for k, (s, c) in sharding.to_host(reduced).items():
            self.sums[k] = self.sums.get(k, 0.0) + s
            self.counts[k] = self.counts.get(k, 0.0) + c

    def means(self, clear: bool = True) -> dict[str, np.ndarray]:
        with np.errstate(invalid="ignore", divide="ignore"):
            out = {k: self.sums[k] / self.counts[k] for k in self.sums}
        if clear:
            self.sums, self.counts = {}, {}
        return out

    def state(self) -> dict:
        """The running sums, as JSON-able lists for a checkpoint's metadata."""
        return {
            "sums": {k: np.asarray(v).tolist() for k, v in self.sums.items()},
            "counts": {k: np.asarray(v).tolist() for k, v in self.counts.items()},
        }

    def load_state(self, saved: dict) -> None:
        self.sums = {k: np.asarray(v, np.float32) for k, v in saved["sums"].items()}
        self.counts = {k: np.asarray(v, np.float32) for k, v in saved["counts"].items()}

    def write(self, rows: list[dict], step: int | None = None) -> None:
        metrics_file.append_rows(self.path, rows)
        if self.board is not None and step is not None:
            self.board.write(rows, step)

    def close(self) -> None:
        if self.board is not None:
            self.board.close()


def seed_rows(fixed: list[dict], counters, lambdas, evaluation: dict, means: dict) -> list[dict]:
    """One row per seed: ``fixed`` fields (step, seed, group, ...), the counters the paper reports
    (MR and what follows from the trial counts), the seed's range, its evaluation and its training
    means since the last row (NaN as null)."""
    env_steps = np.maximum(counters.env_steps, 1)
    rows = []
    for i, row in enumerate(fixed):
        row = {
            **row,
            "curriculum/lambda1": _clean(lambdas[0][i]),
            "curriculum/lambda2": _clean(lambdas[1][i]),
            "curriculum/manual_resets": int(counters.manual_resets[i]),
            "curriculum/trials": int(counters.trials[i]),
            "curriculum/successes": int(counters.successes[i]),
            "curriculum/nonfinite_resets": int(counters.nonfinite_resets[i]),
            "curriculum/total_reset_steps": int(counters.reset_steps[i]),
            "curriculum/reset_step_fraction": float(counters.reset_steps[i] / env_steps[i]),
            "train/continuing_reward": float(counters.task_reward[i] / env_steps[i]),
        }
        row.update({k: _clean(v[i]) for k, v in evaluation.items()})
        row.update({k: _clean(v[i]) for k, v in means.items()})
        rows.append(row)
    return rows
