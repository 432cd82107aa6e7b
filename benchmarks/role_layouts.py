"""The acting role's SAC update and the ways of choosing the role around it, compared without a GPU:
the update alone, the trainer's selection (``jnp.where`` over both roles' learner states, written
back the same way), a stacked role axis (gather the acting learner, scatter back its slice) and
acting and idle slots swapped when the role changes, as ``benchmarks/breakdown.py`` has them. Each
is compiled for a described card (kernels per step, from ``gpu_kernels.target_device``) and on the
CPU backend (XLA's FLOPs and bytes accessed: a deviceless compile has no cost analysis).
``breakdown.py`` times the same on a card.

    JAX_PLATFORMS=cpu JAX_SKIP_CUDA_CONSTRAINTS_CHECK=1 python benchmarks/role_layouts.py --seeds 10

Needs jax's CUDA plugin for the card's kernels (``gpu_kernels.py``'s docstring); prints one JSON row
per layout, then one row (``role_slot_swap_copies``) that counts the copies in the trainer's trade of
the role slots (``speed.role_slots``) against the same trade as a ``lax.cond``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import breakdown  # beside this script
import gpu_kernels
import jax
import jax.numpy as jnp
import throughput

from arl_jax import config as config_lib
from arl_jax.algorithm.trainer import RoleSlots, Trainer
from arl_jax.run.host import kernels_by_kind
from arl_jax.trees import select_tree

# Not breakdown.py's sac_update_swap_when_switched: its swap sits in a loop run on a few steps in a
# hundred, and a static count (kernels in the HLO, XLA's cost analysis) counts the loop's body as
# run on every step. Only a card's time weighs it.
LAYOUTS = ("sac_update", "sac_update_select_role", "sac_update_stacked_role", "sac_update_swap_roles")


def one_seed_shapes(trainer: Trainer):
    """One seed's TrainState, as shapes (nothing is allocated)."""
    return jax.eval_shape(lambda: jax.tree.map(lambda x: x[0], trainer.init_all()))


def study(cfg: config_lib.Config, device: jax.Device, steps: int = 10) -> list[dict]:
    """One row per layout: kernels per step compiled for ``device`` (``steps`` of them scanned, as a
    chunk is) and the CPU backend's FLOPs and bytes of one step of the seeds."""
    trainer = Trainer(cfg)
    one = one_seed_shapes(trainer)
    alternatives, parts = breakdown.parts(trainer, jax.tree.map(lambda s: jnp.zeros(s.shape, s.dtype), one))
    programs = {**parts, **alternatives}
    rows = []
    for name in LAYOUTS:
        fn, carry = programs[name]
        batched = jax.tree.map(lambda x: jax.ShapeDtypeStruct((cfg.seeds, *jnp.shape(x)), x.dtype), carry)

        def scanned(c, fn=fn):
            return (jax.lax.scan(lambda c, _: (fn(c), None), c, None, length=steps)[0],)

        on_device = gpu_kernels.placed_on(batched, device)
        kinds = kernels_by_kind(jax.jit(scanned, donate_argnums=0).lower(on_device).compile().as_text())
        on_cpu = gpu_kernels.placed_on(batched, jax.devices("cpu")[0])
        cost = throughput.cost_of(jax.jit(fn).lower(on_cpu).compile())
        rows.append(
            {
                "layout": name,
                "target": device.device_kind,
                "seeds": cfg.seeds,
                "compute_dtype": cfg.speed.compute_dtype,
                "kernels_per_step": sum(kinds.values()) / steps,
                "cpu_flops_per_step": cost["flops_per_step"],
                "cpu_bytes_per_step": cost["bytes_per_step"],
            }
        )
    return rows


def swap_copies(cfg: config_lib.Config, device: jax.Device) -> dict:
    """Copy instructions in the program that trades every seed's role slots where its role changed,
    compiled for ``device``: as the trainer does it (``RoleSlots.acting_as``, a loop that runs
    once or not at all) and as a ``lax.cond`` with a pass-through branch. The loop keeps its carry
    in place; XLA copies every leaf in the cond's pass-through branch, so the cond would copy both
    slots on every step."""
    trainer = Trainer(cfg)
    one = one_seed_shapes(trainer)
    slots = RoleSlots(one.forward, one.reset, jax.ShapeDtypeStruct((), jnp.bool_))
    batched = jax.tree.map(lambda x: jax.ShapeDtypeStruct((cfg.seeds, *x.shape), x.dtype), slots)
    changes = jax.ShapeDtypeStruct((cfg.seeds,), jnp.bool_)

    def by_loop(slots, forward_now):
        return jax.vmap(RoleSlots.acting_as)(slots, forward_now)

    def by_cond(slots, forward_now):
        change = forward_now != slots.acting_is_forward

        def trade(one: RoleSlots, change):
            traded = one.replace(acting=one.idle, idle=one.acting, acting_is_forward=~one.acting_is_forward)
            return select_tree(change, traded, one)

        return jax.lax.cond(jnp.any(change), lambda s: jax.vmap(trade)(s, change), lambda s: s, slots)

    def copies(fn) -> int:
        placed = gpu_kernels.placed_on((batched, changes), device)
        return jax.jit(fn, donate_argnums=0).lower(*placed).compile().as_text().count(" copy(")

    return {
        "target": device.device_kind,
        "seeds": cfg.seeds,
        "slot_leaves": 2 * len(jax.tree.leaves(one.forward)),
        "copies_by_loop": copies(by_loop),
        "copies_by_cond": copies(by_cond),
    }


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--config", help="config file or name in configs/ (default: the paper's sizes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--target", default=os.path.join(gpu_kernels.HERE, "h100_sxm.txtpb"), help="XLA target config"
    )
    args = p.parse_args(argv)
    cfg = config_lib.load(
        args.config, args.set, seeds=args.seeds, warmup_steps=0, steps=100_000, buffer={"capacity": 1000}
    )
    with open(args.target) as f:
        device = gpu_kernels.target_device(f.read())
    cfg = config_lib.with_concrete_dtype(cfg, "gpu")
    for row in study(cfg, device):
        print(json.dumps(row), flush=True)
    print(json.dumps({"check": "role_slot_swap_copies", **swap_copies(cfg, device)}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
