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

import argparse
import sys
from pathlib import Path

from arl_jax.report.figures import (
    plot_calibration,
    plot_curriculum,
    plot_curves,
    plot_diagnostics,
    plot_starts,
)
from arl_jax.report.runs import (
    RunError,
    banded_groups,
    load_run,
    methods_of,
    name_repeated_methods,
    ranges_of,
)
from arl_jax.report.tables import diagnostics_table, results_table, seeds_table, table2, write_table
from arl_jax.run.arguments import ArgumentParser
from arl_jax.run.paths import unwritable_folder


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
