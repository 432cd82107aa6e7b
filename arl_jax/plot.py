"""Figures and tables from run directories alone: ``python -m arl_jax.plot RUN_DIR...``.

Makes, in ``--out`` (default: ``plots/`` beside the first run):
- ``curves.png``: SR, AS and MR against env steps, mean and standard deviation over seeds, one line
  per method (and success-probability range, where a run sweeps them): the paper's Fig. 3, 6 and 7.
- ``results.md`` and ``results.csv``: final AS, SR and MR as mean and standard deviation, one row
  per run, method and range.
- ``table2.md``: the paper's Table II layout: methods as rows, AS, SR and MR of each task (env) as
  columns, mean ± std over seeds, with the step each is read at and, for the paper's four
  navigation tasks, the paper's own AS / SR / MR beside them.
- ``diagnostics.png``: what explains a curve: both SAC learners' Q values and entropies, the reset
  reward, the discriminator's success probability where the reset phase ends, the share of trials
  that succeed and the reset phase's length, over env steps, as ``curves.png``; and
  ``diagnostics.md``, the same means (with SR and MR) at a few steps, one table per label.
- ``seeds.md``: the same steps seed by seed (SR, AS, MR, trials and trials won, the curriculum's
  diagnostics and the forward critic's): where a mean hides one seed's stall or cold start.
- ``starts.png``: where the trials start, seed by seed: their distance from the goal, C there with
  the band shaded, and C's calibration gap there, against env steps (runs of ours).
- ``calibration.png``: C at the evaluation's starts (with the reset and the forward policy's
  action) against the forward policy's success from them, by distance from the goal, at a few steps.
- ``curriculum_<run>.png``: the discriminator's success probability over the maze at several points
  in training, with the allowed band [lambda1, lambda2] whitened (the paper's Fig. 4 and 5).
"""

from __future__ import annotations

import argparse
import collections
import csv
import sys
import warnings
from pathlib import Path

import matplotlib
import matplotlib.colors
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from arl_jax.run.arguments import ArgumentParser
from arl_jax.run.metrics_file import parse_rows, read_lines  # noqa: E402
from arl_jax.run.paths import unwritable_folder  # noqa: E402
from arl_jax.run.run_dir import RunDirectory  # noqa: E402
from arl_jax.run.saved import read_meta  # noqa: E402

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


def _thousands(value, _position) -> str:
    return f"{value / 1000:g}k" if value else "0"


def plot_curves(runs, path: Path) -> None:
    episodes = "/".join(map(str, sorted({meta["config"]["eval_episodes"] for meta, _ in runs})))
    panels = [(key, title, unit.format(episodes=episodes)) for key, title, unit in CURVES]
    fig, axes = _plot_panels(runs, panels, columns=3)
    axes[0].set_ylim(-0.02, 1.02)
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_diagnostics(runs, path: Path) -> None:
    fig, _ = _plot_panels(runs, DIAGNOSTICS, columns=4)
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _plot_panels(runs, panels: list[tuple[str, str, str]], columns: int) -> tuple:
    """One panel per (metric, title, y label), one line per label: mean and std over seeds."""
    data = series(runs, [key for key, _, _ in panels])
    # A metric no run logged (the reset learner's, in a run of episodic methods) gets no panel.
    panels = [p for p in panels if any(metrics[p[0]] for metrics in data.values())] or panels[:1]
    envs = sorted({meta["config"]["env"] for meta, _ in runs})
    seeds = sorted({meta["config"]["seeds"] for meta, _ in runs})
    rows = -(-len(panels) // columns)
    fig, grid = plt.subplots(rows, columns, figsize=(5 * columns, 4.2 * rows), squeeze=False)
    axes = list(grid.flat)
    for label, metrics in sorted(data.items()):
        for ax, (key, title, unit) in zip(axes, panels, strict=False):
            steps = sorted(metrics[key])
            mean = np.array([np.mean(metrics[key][s]) for s in steps])
            std = np.array([np.std(metrics[key][s]) for s in steps])
            ax.plot(steps, mean, label=label, marker="." if len(steps) < 30 else None)
            ax.fill_between(steps, mean - std, mean + std, alpha=0.2)
            ax.set_title(title)
            ax.set_xlabel("env steps per seed")
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_thousands))
            ax.set_ylabel(unit)
            ax.grid(alpha=0.3)
    for ax in axes[len(panels) :]:
        ax.set_visible(False)  # the last row's spare panels
    if axes[0].get_legend_handles_labels()[0]:
        axes[0].legend(loc="best", fontsize=8)
    fig.suptitle(f"{', '.join(envs)}: mean and std over {'/'.join(map(str, seeds))} seeds")
    fig.tight_layout(rect=(0, 0, 1, 0.97))  # room for the title above the top row
    return fig, axes


STARTS = [
    ("curriculum/start_distance", "trial starts' distance from the goal"),
    ("curriculum/trial_start_prob", "C at the trial starts, band shaded"),
    ("curriculum/calibration_gap", "C at a trial's start minus its outcome"),
]


def plot_starts(runs, path: Path) -> bool:
    """Where the curriculum puts its trials (the paper's Figs. 4-5 over time), seed by seed: per
    label of a method that reads C's band, the trial starts' distance from the goal, C there with
    the allowed band [lambda1, lambda2] shaded, and C's calibration gap at those starts, one thin
    line per seed and their mean; whether any label had such data."""
    per_label: dict = collections.defaultdict(lambda: collections.defaultdict(dict))
    bands: dict = {}
    for meta, rows in runs:
        for row in rows:
            if not np.isfinite(float(row.get("curriculum/lambda1") or np.nan)):
                continue  # a method or range without the band
            label = label_of(meta, row)
            bands[label] = (row["curriculum/lambda1"], row["curriculum/lambda2"])
            per_label[label][row["seed"]][row["step"]] = row
    if not per_label:
        return False
    labels = sorted(per_label)
    fig, grid = plt.subplots(
        len(labels), len(STARTS), figsize=(5 * len(STARTS), 3.6 * len(labels)), squeeze=False
    )
    for axes, label in zip(grid, labels, strict=True):
        for ax, (key, title) in zip(axes, STARTS, strict=True):
            curves = {}
            for seed, by_step in sorted(per_label[label].items()):
                points = [(s, float(r[key])) for s, r in sorted(by_step.items()) if r.get(key) is not None]
                points = [(s, v) for s, v in points if np.isfinite(v)]
                if points:
                    ax.plot(*zip(*points, strict=True), linewidth=0.8, alpha=0.55)
                    curves[seed] = dict(points)
            steps = sorted(set().union(*curves.values())) if curves else []
            mean = [np.mean([c[s] for c in curves.values() if s in c]) for s in steps]
            ax.plot(steps, mean, color="black", linewidth=2, label="mean over seeds")
            if key == "curriculum/trial_start_prob":
                ax.axhspan(*bands[label], color="grey", alpha=0.15, label="band")
                ax.set_ylim(-0.02, 1.02)
            if key == "curriculum/calibration_gap":
                ax.axhline(0.0, color="grey", linewidth=0.8)
            ax.set_title(f"{label}: {title}", fontsize=9)
            ax.set_xlabel("env steps per seed")
            ax.xaxis.set_major_formatter(matplotlib.ticker.FuncFormatter(_thousands))
            ax.grid(alpha=0.3)
        axes[0].set_ylabel("distance (maze: path cells)")
        axes[1].legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


CALIBRATION = [
    ("success", "forward policy's success", "-"),
    ("c_reset", "C(s, a), a ~ pi_r (the band's check)", "--"),
    ("c_forward", "C(s, a), a ~ pi_f", ":"),
]


def plot_calibration(runs, path: Path, points: int = 4) -> bool:
    """C against the forward policy's success by distance from the goal (``calibration/*`` rows: the
    evaluation's uniform starts binned by distance), mean over seeds, one panel per label, one colour
    per log step; whether any run logged them."""
    data: dict = collections.defaultdict(lambda: collections.defaultdict(list))
    for meta, rows in runs:
        for row in rows:
            if "calibration/success_d0" in row:
                data[label_of(meta, row)][row["step"]].append(row)
    if not data:
        return False
    labels = sorted(data)
    fig, axes = plt.subplots(1, len(labels), figsize=(5.5 * len(labels), 4), squeeze=False)
    for ax, label in zip(axes[0], labels, strict=True):
        steps = spread_steps(data[label], points)
        colours = plt.cm.viridis(np.linspace(0, 0.9, len(steps)))
        bins = sorted(
            {
                int(k.rsplit("_d", 1)[1])
                for k in data[label][steps[0]][0]
                if k.startswith("calibration/success_d")
            }
        )
        for step, colour in zip(steps, colours, strict=True):
            for name, title, style in CALIBRATION:
                values = [
                    [float(r.get(f"calibration/{name}_d{b}") or np.nan) for b in bins]
                    for r in data[label][step]
                ]
                with np.errstate(all="ignore"), warnings.catch_warnings():
                    warnings.simplefilter("ignore", RuntimeWarning)  # a bin no seed's starts fell in
                    mean = np.nanmean(np.asarray(values, np.float64), axis=0)
                ax.plot(
                    bins, mean, style, color=colour, label=f"{step:,}: {title}" if name == "success" else None
                )
        for _, title, style in CALIBRATION:
            ax.plot([], [], style, color="grey", label=title)
        ax.set_title(label, fontsize=9)
        ax.set_xlabel("distance from the goal (maze: path cells; last bin: that and beyond)")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6, loc="best")
    fig.suptitle("C against success by distance, at the evaluation starts (mean over seeds)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return True


def spread_steps(steps, points: int) -> list[int]:
    """At most ``points`` of the log steps ``steps``, evenly spaced, the first and the last among them."""
    steps = sorted(steps)
    return sorted({steps[round(i)] for i in np.linspace(0, len(steps) - 1, min(points, len(steps)))})


def diagnostics_table(runs, points: int = 6) -> str:
    """Per label, the mean over seeds of SR, MR and the diagnostics at ``points`` evenly spaced
    log steps (the first and the last among them)."""
    keys = ["eval/success_rate", "curriculum/manual_resets"] + [key for key, *_ in DIAGNOSTICS]
    data = series(runs, keys)
    header = "| step | SR | MR | " + " | ".join(title for _, title, _ in DIAGNOSTICS) + " |"
    out = []
    for label, metrics in sorted(data.items()):
        picked = spread_steps(set().union(*(metrics[k] for k in keys)), points)
        out += [f"### {label}", "", header, "| --- " * (len(keys) + 1) + "|"]
        for step in picked:
            cells = [f"{np.mean(metrics[k][step]):.3g}" if metrics[k].get(step) else "-" for k in keys]
            out.append(f"| {step:,} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


# (key, column, digits) of seeds.md: evaluations at the row's step and counts so far, then means since
# the last row.
PER_SEED = [
    ("eval/success_rate", "SR", 2),
    ("eval/avg_steps", "AS", 0),
    ("curriculum/manual_resets", "MR", 0),
    ("curriculum/trials", "trials", 0),
    ("curriculum/successes", "won", 0),
    ("curriculum/reset_length", "reset len", 0),
    ("curriculum/trial_start_prob", "C at start", 2),
    ("curriculum/calibration_gap", "C - outcome", 2),
    ("curriculum/forward_in_goal", "fwd in goal", 2),
    ("curriculum/start_distance", "start dist", 1),
    ("forward/q", "Q", 0),
    ("eval/forward_q_bias", "Q bias", 1),
    ("forward/entropy", "fwd entropy", 2),
]


def seeds_table(runs, points: int = 6) -> str:
    """Per label, each seed's :data:`PER_SEED` values at ``points`` evenly spaced log steps (as
    :func:`diagnostics_table`), seed by seed within each step; "-" where a value did not apply."""
    per_label: dict = collections.defaultdict(lambda: collections.defaultdict(dict))
    for meta, rows in runs:
        for row in rows:
            per_label[label_of(meta, row)][row["step"]][row["seed"]] = row
    header = "| step | seed | " + " | ".join(title for _, title, _ in PER_SEED) + " |"
    out = []
    for label, by_step in sorted(per_label.items()):
        picked = spread_steps(by_step, points)
        out += [f"### {label}", "", header, "| --- " * (len(PER_SEED) + 2) + "|"]
        for step in picked:
            for seed, row in sorted(by_step[step].items()):
                cells = [_cell(row.get(key), digits) for key, _, digits in PER_SEED]
                out.append(f"| {step:,} | {seed} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def _cell(value, digits: int) -> str:
    if value is None or not np.isfinite(float(value)):
        return "-"
    return f"{float(value):.{digits}f}"


def results_table(runs) -> list[dict]:
    """Per run and label at its last log step: AS, SR and MR (mean and std over seeds), AS over the
    successful episodes only (``AS_succ``), MR per million steps (``MR_per_M``), and the untrained
    policy's SR and AS at step 0 (``SR0``, ``AS0``), so a reader sees how much was learned."""
    table = []
    for meta, rows in runs:
        last = max(r["step"] for r in rows)
        final = [r for r in rows if r["step"] == last]
        for label in sorted({label_of(meta, r) for r in final}):
            group = [r for r in final if label_of(meta, r) == label]
            start = [r for r in rows if r["step"] == 0 and label_of(meta, r) == label]
            entry = {"env": meta["config"]["env"], "method": label, "steps": last, "seeds": len(group)}
            for key, name, rows_of in (
                ("eval/avg_steps", "AS", group),
                ("eval/success_rate", "SR", group),
                ("curriculum/manual_resets", "MR", group),
                ("eval/success_steps", "AS_succ", group),
                ("eval/success_rate", "SR0", start),
                ("eval/avg_steps", "AS0", start),
            ):
                values = [float(r[key]) for r in rows_of if r.get(key) is not None]
                values = [v for v in values if np.isfinite(v)]
                entry[f"{name}_mean"] = float(np.mean(values)) if values else float("nan")
                entry[f"{name}_std"] = float(np.std(values)) if values else float("nan")
            per_million = 1e6 / last if last else float("nan")
            entry["MR_per_M_mean"] = entry["MR_mean"] * per_million
            entry["MR_per_M_std"] = entry["MR_std"] * per_million
            table.append(entry)
    return table


def _mean_std(entry: dict, name: str, digits: int) -> str:
    """A results_table entry's ``name`` (AS, SR, MR, ...) as mean ± std; "-" where nothing was measured."""
    if not np.isfinite(entry[f"{name}_mean"]):
        return "-"
    return f"{entry[f'{name}_mean']:.{digits}f} ± {entry[f'{name}_std']:.{digits}f}"


def write_table(table: list[dict], out: Path) -> None:
    with open(out / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    lines = [
        "| env | method | steps | seeds | AS (lower is better) | AS of successes | SR (higher is better) "
        "| SR at step 0 | AS at step 0 | MR (lower is better) | MR per 1M steps |",
        "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for t in table:
        lines.append(
            f"| {t['env']} | {t['method']} | {t['steps']:,} | {t['seeds']} | {_mean_std(t, 'AS', 1)} "
            f"| {_mean_std(t, 'AS_succ', 1)} | {_mean_std(t, 'SR', 2)} | {_mean_std(t, 'SR0', 2)} "
            f"| {_mean_std(t, 'AS0', 1)} | {_mean_std(t, 'MR', 1)} | {_mean_std(t, 'MR_per_M', 0)} |"
        )
    (out / "results.md").write_text("\n".join(lines) + "\n")


def banded_groups(meta: dict) -> list[int]:
    """The groups of a run whose reset phase reads C's band (ours, but not its ``none`` range); the
    first group if none does."""
    groups = zip(methods_of(meta), ranges_of(meta), strict=True)
    return [i for i, (method, r) in enumerate(groups) if method == "ours" and r != "none"] or [0]


TABLE2_ORDER = ("reset_rl", "oracle_rl", "lnt", "r3l", "ours")  # the paper's rows, top to bottom

# The paper's Table II (Lee & Seo): (AS, SR, MR) per env and method, printed beside a run's own
# numbers for comparison. The paper reads them at the end of training (its MR for ResetRL and
# OracleRL, one manual reset per episode, gives the episodes it trained: 6,000 on 1way, 10,000 on
# 2way and 4way, 5,000 on the ant maze).
PAPER_TABLE2 = {
    "maze2d_1way": {
        "reset_rl": (113.3, 0.98, 6000.0),
        "oracle_rl": (81.5, 1.00, 6000.0),
        "lnt": (86.6, 0.99, 1887.6),
        "r3l": (121.9, 0.91, 1410.6),
        "ours": (82.4, 0.99, 593.0),
    },
    "maze2d_2way": {
        "reset_rl": (71.5, 0.99, 10000.0),
        "oracle_rl": (41.2, 1.00, 10000.0),
        "lnt": (80.1, 0.97, 63.5),
        "r3l": (48.9, 0.98, 810.3),
        "ours": (46.4, 0.98, 642.7),
    },
    "maze2d_4way": {
        "reset_rl": (175.9, 0.53, 10000.0),
        "oracle_rl": (30.9, 1.00, 10000.0),
        "lnt": (180.0, 0.52, 195.8),
        "r3l": (31.8, 1.00, 715.7),
        "ours": (32.1, 1.00, 605.7),
    },
    "antmaze_4way": {
        "reset_rl": (1417.7, 0.48, 5000.0),
        "oracle_rl": (198.3, 0.95, 5000.0),
        "lnt": (2032.8, 0.17, 976.9),
        "r3l": (801.5, 0.72, 541.7),
        "ours": (368.0, 0.89, 499.1),
    },
}


def _table2_rank(label: str) -> tuple[int, str]:
    base = label.split(" ")[0]
    return (TABLE2_ORDER.index(base) if base in TABLE2_ORDER else len(TABLE2_ORDER), label)


def table2(table: list[dict]) -> str:
    """The paper's Table II layout from :func:`results_table`'s entries: one row per method (in the
    paper's order), AS, SR and MR of each env, the step they are read at, and for the paper's envs
    the paper's own AS / SR / MR beside them."""
    env_names = sorted({t["env"] for t in table})
    # The env is the column here, so runs of several envs share a row per method.
    cells = {(t["method"].removeprefix(f"{t['env']}: "), t["env"]): t for t in table}
    methods = sorted({method for method, _ in cells}, key=_table2_rank)
    columns = [
        f"{e} AS | {e} AS of successes | {e} SR | {e} SR at step 0 | {e} MR | {e} MR per 1M steps | {e} step"
        + (f" | {e} Table II AS / SR / MR" if e in PAPER_TABLE2 else "")
        for e in env_names
    ]
    header = "| method | " + " | ".join(columns) + " |"
    widths = sum(8 if e in PAPER_TABLE2 else 7 for e in env_names)
    lines = [header, "| --- |" + " --- |" * widths]
    for method in methods:
        row = [method]
        for env in env_names:
            t = cells.get((method, env))
            if t is None:
                row += ["-"] * 7
            else:
                row += [
                    _mean_std(t, "AS", 1),
                    _mean_std(t, "AS_succ", 1),
                    _mean_std(t, "SR", 2),
                    _mean_std(t, "SR0", 2),
                    _mean_std(t, "MR", 1),
                    _mean_std(t, "MR_per_M", 0),
                    f"{t['steps']:,} ({t['seeds']} seed{'s' if t['seeds'] != 1 else ''})",
                ]
            if env in PAPER_TABLE2:
                paper = PAPER_TABLE2[env].get(method.split(" ")[0])
                row.append("-" if paper is None else f"{paper[0]:.1f} / {paper[1]:.2f} / {paper[2]:.1f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"


def mark_maze(ax, grid) -> bool:
    """On a maze's probe grid (it has a goal), mark the goal and the initial state (ResetRL's and
    LNT's start); whether it is a maze."""
    if "goal" not in grid:
        return False
    ax.plot(*grid["goal"], marker="*", color="red", markersize=13, linestyle="none", label="goal")
    ax.plot(*grid["initial"], marker="X", color="orange", markersize=10, linestyle="none", label="initial")
    return True


def _span(values) -> tuple[float, float]:
    """The first and last of a probe grid's coordinates, widened by half a unit where there is only
    one (an env whose probes lie on a line)."""
    low, high = float(values[0]), float(values[-1])
    return (low - 0.5, high + 0.5) if low == high else (low, high)


def plot_curriculum(
    run_dir: Path, meta: dict, path: Path, group: int = 0, panels: int = 4, seed: int | None = None
) -> bool:
    """C over the maze at ``panels`` eval steps: the mean over the seeds of range ``group``, or that
    group's seed ``seed`` alone; the goal and the initial state marked where the grid has them."""
    grid_dir = run_dir / "curriculum_grid"
    files = sorted(grid_dir.glob("step_*.npy"))
    if not (grid_dir / "grid.npz").is_file() or not files:
        return False
    grid = np.load(grid_dir / "grid.npz")
    xs, ys, free = grid["x"], grid["y"], grid["free"]
    chosen = [files[int(round(i))] for i in np.linspace(0, len(files) - 1, min(panels, len(files)))]
    seeds = meta["config"]["seeds"]
    ranges = ranges_of(meta)
    lambda1, lambda2 = (None, None) if ranges[group] == "none" else map(float, ranges[group].split("/"))
    fig, axes = plt.subplots(1, len(chosen), figsize=(4 * len(chosen) + 1, 4), squeeze=False)
    image = None
    for ax, file in zip(axes[0], chosen, strict=True):
        probs = np.load(file).astype(np.float32)[group * seeds : (group + 1) * seeds]
        probs = probs.mean(axis=0) if seed is None else probs[seed]
        field = np.full(free.shape, np.nan, np.float32)
        field[free] = probs
        extent = (*_span(xs), *_span(ys))
        image = ax.imshow(field, origin="lower", extent=extent, vmin=0, vmax=1, cmap="viridis")
        ax.imshow(np.where(free, np.nan, 1.0), origin="lower", extent=extent, cmap="Greys", vmin=0, vmax=1.5)
        if lambda1 is not None:
            in_band = (field >= lambda1) & (field <= lambda2)
            ax.imshow(
                np.where(in_band, 1.0, np.nan),
                origin="lower",
                extent=extent,
                alpha=0.45,
                cmap=matplotlib.colors.ListedColormap(["white"]),
            )
        mark_maze(ax, grid)
        ax.set_title(f"step {int(file.stem.split('_')[1]):,}")
        ax.set_xlabel(str(grid["x_label"]) if "x_label" in grid else "x (m)")
        ax.set_aspect("equal" if "goal" in grid else "auto")
    # One y label: the panels share their axes, and a label on each runs into its neighbour's ticks.
    axes[0][0].set_ylabel(str(grid["y_label"]) if "y_label" in grid else "y (m)")
    if "goal" in grid:
        axes[0][0].legend(loc="upper left", fontsize=7, framealpha=0.6)
    band = "no band (none)" if lambda1 is None else f"whitened: allowed band {lambda1} <= C <= {lambda2}"
    which = f"mean over {seeds} seeds" if seed is None else f"seed {seed} of {seeds}"
    fig.suptitle(f"{meta['config']['env']} ({methods_of(meta)[group]}): C(s, a), a ~ pi_r, {which}; {band}")
    fig.colorbar(image, ax=axes[0].tolist(), label="success probability C(s, a)")
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return True


def write_all(runs, run_dirs: list[Path], out: Path, curriculum_seed: int | None) -> list[Path]:
    """Every figure and table of the module docstring into ``out``; the paths made."""
    plot_curves(runs, out / "curves.png")
    plot_diagnostics(runs, out / "diagnostics.png")
    (out / "diagnostics.md").write_text(diagnostics_table(runs))
    (out / "seeds.md").write_text(seeds_table(runs))
    table = results_table(runs)
    write_table(table, out)
    starts = plot_starts(runs, out / "starts.png")
    calibration = plot_calibration(runs, out / "calibration.png")
    (out / "table2.md").write_text(table2(table))
    made = [
        out / "curves.png",
        out / "diagnostics.png",
        out / "diagnostics.md",
        out / "seeds.md",
        out / "results.md",
        out / "results.csv",
        out / "table2.md",
    ] + ([out / "starts.png"] if starts else [])
    made += [out / "calibration.png"] if calibration else []
    for run_dir, (meta, _) in zip(run_dirs, runs, strict=True):
        ranges, methods = ranges_of(meta), methods_of(meta)
        for group in banded_groups(meta):
            # A sweep gets one figure per group, named after its method and range.
            suffix = f"_{methods[group]}" if len(set(methods)) > 1 else ""
            suffix += f"_{ranges[group].replace('/', '-')}" if methods.count(methods[group]) > 1 else ""
            path = out / f"curriculum_{run_dir.name}{suffix}.png"
            if plot_curriculum(run_dir, meta, path, group, seed=curriculum_seed):
                made.append(path)
    return made


def main(argv: list[str] | None = None) -> int:
    p = ArgumentParser(
        prog="python -m arl_jax.plot",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("runs", nargs="+", type=Path, help="run directories")
    p.add_argument("--out", type=Path, help="output folder (default: plots/ beside the first run)")
    p.add_argument(
        "--max-step", type=int, help="use rows up to this env step only (compare runs at equal steps)"
    )
    p.add_argument(
        "--curriculum-seed",
        type=int,
        metavar="I",
        help="curriculum figures of seed I alone (default: the mean over each group's seeds)",
    )
    args = p.parse_args(argv)
    # A run named twice (plot A A, or A and ./A) is one run: its rows counted once.
    unique: dict[Path, Path] = {}
    for run in args.runs:
        unique.setdefault(run.resolve(), run)
    args.runs = list(unique.values())
    try:
        runs = [load_run(r) for r in args.runs]
    except RunError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    if args.max_step is not None and args.max_step < 0:
        print(f"error: --max-step must be >= 0, got {args.max_step}", file=sys.stderr)
        return 2
    fewest = min(meta["config"]["seeds"] for meta, _ in runs)
    if args.curriculum_seed is not None and not 0 <= args.curriculum_seed < fewest:
        print(f"error: --curriculum-seed must lie in [0, {fewest}) (seeds per group)", file=sys.stderr)
        return 2
    out = args.out or args.runs[0].parent / "plots"
    if problem := unwritable_folder(out):
        print(f"error: {problem}", file=sys.stderr)
        return 2
    out.mkdir(parents=True, exist_ok=True)
    name_repeated_methods(args.runs, runs)
    if args.max_step is not None:
        runs = [(meta, [r for r in rows if r["step"] <= args.max_step]) for meta, rows in runs]
    made = write_all(runs, args.runs, out, args.curriculum_seed)
    print("\n".join(str(m) for m in made))
    return 0


if __name__ == "__main__":
    sys.exit(main())
