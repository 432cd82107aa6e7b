"""The figures: curves, diagnostics, where trials start, C's calibration, and C over the maze."""

from __future__ import annotations

import collections
import warnings
from pathlib import Path

import matplotlib
import matplotlib.colors
import matplotlib.ticker

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from arl_jax.report.runs import (  # noqa: E402
    CURVES,
    DIAGNOSTICS,
    label_of,
    methods_of,
    ranges_of,
    series,
    spread_steps,
)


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
