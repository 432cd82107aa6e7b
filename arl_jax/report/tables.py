"""The tables: results (AS, SR, MR), the diagnostics and the seeds at a few steps, and the paper's
Table II layout beside the paper's own numbers (``paper_table2.csv``)."""

from __future__ import annotations

import collections
import csv
import functools
from pathlib import Path

import numpy as np

from arl_jax.report.runs import DIAGNOSTICS, label_of, series, spread_steps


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


TABLE2_ORDER = ("reset_rl", "oracle_rl", "lnt", "r3l", "ours")  # the paper's rows, top to bottom


@functools.cache
def paper_table2() -> dict[str, dict[str, tuple[float, float, float]]]:
    """The paper's Table II (Lee & Seo): (AS, SR, MR) per env and method, printed beside a run's own
    numbers (``paper_table2.csv`` beside this file). The paper reads them at the end of training (its MR
    for ResetRL and OracleRL, one manual reset per episode, gives the episodes it trained: 6,000 on
    1way, 10,000 on 2way and 4way, 5,000 on the ant maze)."""
    out: dict[str, dict[str, tuple[float, float, float]]] = {}
    with open(Path(__file__).with_name("paper_table2.csv"), newline="") as f:
        for row in csv.DictReader(f):
            out.setdefault(row["env"], {})[row["method"]] = (
                float(row["AS"]),
                float(row["SR"]),
                float(row["MR"]),
            )
    return out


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
        + (f" | {e} Table II AS / SR / MR" if e in paper_table2() else "")
        for e in env_names
    ]
    header = "| method | " + " | ".join(columns) + " |"
    widths = sum(8 if e in paper_table2() else 7 for e in env_names)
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
            if env in paper_table2():
                paper = paper_table2()[env].get(method.split(" ")[0])
                row.append("-" if paper is None else f"{paper[0]:.1f} / {paper[1]:.2f} / {paper[2]:.1f}")
        lines.append("| " + " | ".join(row) + " |")
    return "\n".join(lines) + "\n"
