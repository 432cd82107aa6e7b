"""Kernels, FLOPs and bytes per training step on a GPU that is not here: the training chunk compiled
for a described card (XLA's deviceless compile), its kernels counted by kind and by the step's
stage, and XLA's cost analysis (FLOPs and bytes accessed) of one step. XLA gives no cost analysis
for a deviceless compile, so those two come from the CPU backend's compile of the same step (the
row says which backend); on the card, ``throughput.py --floor`` gives the card's own.

The kernel count alone did not predict the card's time (benchmarks/RESULTS.md: the stacked pass
cut kernels and was slower), so the row carries FLOPs and bytes beside it. The counts come from
the same compiler passes a real card runs; only the autotuner's choices (tile sizes, which gemm
backend) cannot be made without the card, so a gemm may be a different kind of kernel on the card,
but not a different number. ``compute_dtype=auto`` is resolved as on a GPU (bfloat16).

Needs jax's CUDA plugin (`pip install "jax[cuda12]==<the device's jax>"`), not a GPU:

    JAX_PLATFORMS=cpu JAX_SKIP_CUDA_CONSTRAINTS_CHECK=1 \\
        python benchmarks/gpu_kernels.py --env maze2d_1way --seeds 10 [--set KEY=VALUE] [--hlo F]

The card is described by an XLA target config (``--target``, default ``h100_sxm.txtpb`` beside
this file: an NVIDIA H100 80GB HBM3 as XLA's own GPU specs describe it). Prints one JSON row and
the kernels per step by kind and by stage.
"""

from __future__ import annotations

import argparse
import gzip
import json
import os
import sys

import jax
from kernels import kernels_by_kind, kernels_by_scope  # beside this script
from throughput import benchmark_config, chunk_program, cost  # beside this script

from arl_jax import config as config_lib
from arl_jax import scopes
from arl_jax.algorithm.trainer import Trainer

HERE = os.path.dirname(os.path.abspath(__file__))


def target_device(target_config: str) -> jax.Device:
    """A compile-only CUDA device described by ``target_config`` (XLA TargetConfig text)."""
    from jax.experimental import topologies

    try:
        topology = topologies.get_topology_desc(
            platform="cuda", topology="1x1x1", target_config=target_config
        )
    except (NotImplementedError, RuntimeError) as e:
        raise SystemExit(
            "no CUDA plugin to compile with: install jax[cuda12] at the device's jax version and run with"
            f" JAX_PLATFORMS=cpu JAX_SKIP_CUDA_CONSTRAINTS_CHECK=1 ({type(e).__name__}: {e})"
        ) from e
    return topology.devices[0]


def compile_chunk(cfg: config_lib.Config, device: jax.Device) -> str:
    """Optimized HLO of the training chunk (``throughput.chunk_program``) for ``device``, from the
    state's shapes only (nothing is allocated)."""
    trainer = Trainer(cfg)
    shapes = jax.eval_shape(
        jax.vmap(trainer.init), trainer.seed_keys(), *trainer.seed_lambdas(), trainer.seed_methods()
    )
    return chunk_program(trainer).lower(placed_on(shapes, device)).compile().as_text()


def placed_on(shapes, device: jax.Device):
    """``shapes`` (a pytree of ShapeDtypeStructs) placed on ``device``, to compile for it without
    allocating anything."""
    sharding = jax.sharding.SingleDeviceSharding(device)
    return jax.tree.map(lambda s: jax.ShapeDtypeStruct(s.shape, s.dtype, sharding=sharding), shapes)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="maze2d_1way")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--chunk", type=int, default=100, help="steps per compiled chunk")
    p.add_argument("--capacity", type=int, default=100_000, help="buffer capacity per seed and role")
    p.add_argument("--config", help="config file or name in configs/ (default: the paper's sizes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument("--target", default=os.path.join(HERE, "h100_sxm.txtpb"), help="XLA target config")
    p.add_argument("--hlo", help="also write the optimized HLO here (gzipped text)")
    args = p.parse_args(argv)

    cfg = config_lib.with_concrete_dtype(benchmark_config(args, args.seeds, []), "gpu")
    with open(args.target) as f:
        device = target_device(f.read())
    hlo = compile_chunk(cfg, device)
    if args.hlo:
        with gzip.open(args.hlo, "wt") as f:
            f.write(hlo)
    kinds = kernels_by_kind(hlo)
    stages = kernels_by_scope(hlo, scopes.NAMES)
    row = {
        "benchmark": "gpu_kernels",
        "env": args.env,
        "seeds": args.seeds,
        "target": device.device_kind,
        "jax": jax.__version__,
        "overrides": args.set,
        "kernels_per_step": sum(kinds.values()) / args.chunk,
        "kernels_per_step_by_kind": {k: v / args.chunk for k, v in kinds.most_common()},
        "kernels_per_step_by_scope": {k: v / args.chunk for k, v in stages.most_common()},
        "compute_dtype": cfg.speed.compute_dtype,
        # XLA has no cost analysis for a deviceless compile (it returns None): the CPU backend's.
        "cost_backend": "cpu",
        **cost(cfg),
    }
    print(json.dumps(row), flush=True)
    print(
        f"{row['kernels_per_step']:.0f} kernels, {row['flops_per_step'] / 1e9:.2f} GFLOP and"
        f" {row['bytes_per_step'] / 1e6:,.0f} MB accessed per step ({device.device_kind}, {args.seeds} seeds,"
        f" {cfg.speed.compute_dtype}; FLOPs and bytes from the {row['cost_backend']} backend's cost analysis)"
    )
    for title in ("kind", "scope"):
        counts = row[f"kernels_per_step_by_{title}"]
        print(f"  by {title}: " + ", ".join(f"{k} {v:.0f}" for k, v in counts.items() if v >= 0.5))
    return 0


if __name__ == "__main__":
    sys.exit(main())
