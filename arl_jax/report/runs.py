"""A run directory's rows and meta for the figures and tables: loaded, labelled, and each metric's
series over env steps; the metrics the figures and tables show."""

from __future__ import annotations

import collections
import sys
from pathlib import Path

import numpy as np

from arl_jax.run.metrics_file import parse_rows, read_lines
from arl_jax.run.run_dir import RunDirectory
from arl_jax.run.saved import read_meta

CURVES = [
    ("eval/success_rate", "success rate (SR)", "fraction of {episodes} uniform starts per seed"),
    ("eval/avg_steps", "average episode steps (AS)", "env steps"),
    ("curriculum/manual_resets", "manual resets (MR)", "cumulative count"),
]

# (key, title): means since the last log row, so each point is the behaviour between two rows
# (eval/ keys: measured at the row's step).
DIAGNOSTICS = [
    ("forward/q", "forward Q", "Q(s, a), mean over the batch"),
    ("forward/entropy", "forward policy entropy", "nats"),
    ("eval/forward_q_bias", "forward critic bias (Q - Monte-Carlo return)", "return units"),
    ("reset/q", "reset Q", "Q(s, a), mean over the batch"),
    ("reset/entropy", "reset policy entropy", "nats"),
    ("reset/reward", "reset reward (RND bonus)", "reward per step"),
    ("curriculum/disc_prob", "C(s, a) where a reset phase ends", "probability"),
    ("curriculum/trial_success", "share of trials that succeed", "fraction"),
    ("curriculum/reset_length", "reset phase length (steps)", "env steps"),
    ("curriculum/forward_in_goal", "share of new forward transitions in the goal", "fraction"),
    ("curriculum/start_distance", "trial starts' distance from the goal", "env's goal_distance unit"),
    ("curriculum/trial_start_prob", "C where the trials that ended began", "probability"),
    ("curriculum/calibration_gap", "C at a trial's start minus its outcome", "probability"),
    ("forward/target_clipped", "forward TD targets clipped (forward.clip_target)", "fraction"),
]


class RunError(ValueError):
    """A directory that is not a readable run."""


def load_run(run_dir: Path) -> tuple[dict, list[dict]]:
    """A run's config and metric rows; ``metrics.jsonl.gz`` stands for ``metrics.jsonl`` (a run
    committed under ``results/``)."""
    config_path, metrics_path = run_dir / "config.json", run_dir / "metrics.jsonl"
    if not metrics_path.is_file() and (run_dir / "metrics.jsonl.gz").is_file():
        metrics_path = run_dir / "metrics.jsonl.gz"
    if not config_path.is_file() or not metrics_path.is_file():
        raise RunError(f"{run_dir} is not a run directory (needs config.json and metrics.jsonl)")
    RunDirectory(run_dir).note_if_running()
    try:
        meta = read_meta(run_dir)
        lines, torn = read_lines(metrics_path)
    except (ValueError, OSError, EOFError) as e:  # a damaged config.json or metrics file
        raise RunError(f"{run_dir}: cannot read its config.json or metrics ({e})") from None
    if torn:
        print(f"warning: {metrics_path}: skipped a torn last line (cut off mid-write)", file=sys.stderr)
    try:
        rows = parse_rows(metrics_path, lines)
    except ValueError as e:
        raise RunError(str(e)) from None
    if not rows:
        raise RunError(f"{metrics_path} has no rows yet")
    return meta, rows


def ranges_of(meta: dict) -> list[str]:
    """A run's success-probability ranges, one per group (runs from before sweeps have one)."""
    return meta.get("ranges", ["0.3/0.7"])


def methods_of(meta: dict) -> list[str]:
    """A run's method of each group (runs from before method sweeps have one method)."""
    return meta.get("methods", [meta["config"]["method"]] * len(ranges_of(meta)))


def method_of(meta: dict, row: dict) -> str:
    """The row's method, with the run's directory name where several runs of one method are
    compared (``run_name``, set by :func:`name_repeated_methods`), and its env where the runs
    compared span several (``show_env``): runs are grouped by env and method, never pooled across envs."""
    method = row.get("method", meta["config"]["method"])
    method = f"{method} ({meta['run_name']})" if "run_name" in meta else method
    return f"{meta['config']['env']}: {method}" if meta.get("show_env") else method


def label_of(meta: dict, row: dict) -> str:
    """:func:`method_of`, with the range where the run sweeps that method's ranges."""
    method = row.get("method", meta["config"]["method"])
    several_ranges = methods_of(meta).count(method) > 1
    return f"{method_of(meta, row)} [{row['range']}]" if several_ranges else method_of(meta, row)


def name_repeated_methods(run_dirs: list[Path], runs: list[tuple[dict, list[dict]]]) -> None:
    """Runs of one env that share a method (an ablation of some setting) get their directory's name
    in their labels, so their curves and table rows stay apart instead of pooling their seeds."""
    several_envs = len({meta["config"]["env"] for meta, _ in runs}) > 1
    keys = [{(meta["config"]["env"], m) for m in methods_of(meta)} for meta, _ in runs]
    for i, (run_dir, (meta, _)) in enumerate(zip(run_dirs, runs, strict=True)):
        if any(keys[i] & other for j, other in enumerate(keys) if j != i):
            meta["run_name"] = run_dir.name
        if several_envs:
            meta["show_env"] = True


def series(
    runs: list[tuple[dict, list[dict]]], keys: list[str]
) -> dict[str, dict[str, dict[int, list[float]]]]:
    """label -> metric -> step -> values over seeds (NaN, a metric that did not apply, left out)."""
    out: dict = collections.defaultdict(
        lambda: collections.defaultdict(lambda: collections.defaultdict(list))
    )
    for meta, rows in runs:
        for row in rows:
            for key in keys:
                if row.get(key) is not None and np.isfinite(float(row[key])):
                    out[label_of(meta, row)][key][row["step"]].append(float(row[key]))
    return out


def spread_steps(steps, points: int) -> list[int]:
    """At most ``points`` of the log steps ``steps``, evenly spaced, the first and the last among them."""
    steps = sorted(steps)
    return sorted({steps[round(i)] for i in np.linspace(0, len(steps) - 1, min(points, len(steps)))})


def banded_groups(meta: dict) -> list[int]:
    """The groups of a run whose reset phase reads C's band (ours, but not its ``none`` range); the
    first group if none does."""
    groups = zip(methods_of(meta), ranges_of(meta), strict=True)
    return [i for i, (method, r) in enumerate(groups) if method == "ours" and r != "none"] or [0]
