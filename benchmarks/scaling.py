"""Throughput against seed count, one line per env, device and variant (``--set`` overrides,
XLA_FLAGS, the per-seed Python loop as a dashed line), from throughput.py's JSON lines.

python benchmarks/throughput.py --seeds 1,10,100,1000 > tp.jsonl
python benchmarks/scaling.py tp.jsonl [more.jsonl ...] --out scaling.png
"""

from __future__ import annotations

import argparse
import collections
import json
import sys

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("files", nargs="+", help="files of throughput.py output (JSON lines are read)")
    p.add_argument("--out", default="scaling.png")
    args = p.parse_args(argv)
    series = collections.defaultdict(dict)
    for name in args.files:
        for line in open(name):
            if not line.startswith("{"):
                continue
            row = json.loads(line)
            if row.get("benchmark") != "full_training_step":
                continue
            variant = ", ".join([*row.get("overrides", []), *(["XLA_FLAGS"] if row.get("xla_flags") else [])])
            series[(row["env"], row["device"], variant)][row["seeds"]] = row["seed_steps_per_s"]
            if "python_loop" in row:
                loop = (row["env"], row["device"], "per-seed Python loop")
                series[loop][row["seeds"]] = row["python_loop"]["seed_steps_per_s"]
    if not series:
        print("no full_training_step rows found", file=sys.stderr)
        return 1

    # One panel for GPUs and one for CPUs: their figures differ by 100x and would crowd one axis.
    def panel_of(device: str) -> str:
        return "cpu" if device == "cpu" else "gpu"

    panels = [p for p in ("gpu", "cpu") if any(panel_of(d) == p for _, d, _ in series)]
    fig, axes = plt.subplots(1, len(panels), figsize=(8 * len(panels), 5.2), squeeze=False)
    # Distinct colours for up to 20 lines per panel (the default cycle repeats after 10), one
    # marker per device.
    colours = plt.get_cmap("tab20").colors
    devices = sorted({device for _, device, _ in series})
    markers = {device: "osD^vP*X"[i % 8] for i, device in enumerate(devices)}
    for ax, panel in zip(axes[0], panels, strict=True):
        mine = sorted(k for k in series if panel_of(k[1]) == panel)
        for i, (env, device, variant) in enumerate(mine):
            points = series[(env, device, variant)]
            seeds = sorted(points)
            ax.plot(
                seeds,
                [points[n] for n in seeds],
                marker=markers.get(device, "o"),
                color=colours[i % len(colours)],
                linestyle="--" if variant == "per-seed Python loop" else "-",
                label=", ".join(x for x in (env, device, variant) if x),
            )
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("seeds trained in parallel")
        ax.set_ylabel("seed-steps per second (full training step)")
        ax.set_title(f"arl-jax throughput against seed count: {panel.upper()}")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(0.0, -0.14), ncol=2)  # below: lines cross
    fig.tight_layout()
    fig.savefig(args.out, dpi=110)
    print(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
