"""Seeds spread over devices with JAX's own sharding: a one-axis ``seed`` mesh.

Seeds are independent, so each device runs the vmapped step on its own slice of the seed axis
(``shard_map``) and nothing but logged metrics ever leaves a device. Every leaf of the
TrainState, and of every per-seed output, is sharded along its leading (seed) axis.

Across hosts (``arl_jax.run.distributed`` starts them), the mesh spans every host's devices, and
only process 0 writes logs and checkpoints metadata.
"""

from __future__ import annotations

import itertools
import sys

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

SEED_AXIS = "seed"
SEEDS = PartitionSpec(SEED_AXIS)
REPLICATED = PartitionSpec()


class ShardingError(ValueError):
    """Seeds and devices that cannot be matched."""


def device_count_for(n_seeds: int, requested: int | None = None, available: int | None = None) -> int:
    """How many devices the seeds are spread over: ``requested`` (which must divide the seeds and
    exist), else the most of the available devices that divide the seed count evenly."""
    available = jax.device_count() if available is None else available
    if requested is not None:
        if not 1 <= requested <= available:
            raise ShardingError(f"devices={requested}, but {available} device(s) are visible")
        if n_seeds % requested:
            raise ShardingError(
                f"{n_seeds} seeds do not divide over {requested} devices; use a multiple of {requested} "
                f"seeds or another device count"
            )
        return requested
    count = max(d for d in range(1, available + 1) if n_seeds % d == 0)
    if count < available:
        print(
            f"note: {n_seeds} seeds use {count} of {available} devices (seeds must divide evenly; "
            f"a multiple of {available} seeds uses them all)",
            file=sys.stderr,
        )
    return count


def seed_mesh(n_devices: int) -> Mesh:
    """A mesh of the first ``n_devices`` devices along the seed axis."""
    return Mesh(np.asarray(jax.devices()[:n_devices]), (SEED_AXIS,))


def seed_sharding(mesh: Mesh) -> NamedSharding:
    return NamedSharding(mesh, SEEDS)


def per_device(fn, mesh: Mesh, in_specs=SEEDS, out_specs=SEEDS):
    """``fn`` (already vmapped over seeds) run by each device on its own seeds. Replication checks
    are off: MJX's solver loop trips them, and every output is per seed, so there is nothing to check."""
    return jax.shard_map(fn, mesh=mesh, in_specs=in_specs, out_specs=out_specs, check_vma=False)


_barriers = itertools.count()


def barrier(timeout_s: int = 3600) -> None:
    """Wait until every process gets here (a multi-host run; nothing on one process), through
    jax.distributed's coordination service. A collective over gloo gives up after 30 s, and one
    host may reach the next one minutes after another (its compile took longer)."""
    if jax.process_count() > 1:
        from jax._src import distributed  # the client behind jax.distributed; no public barrier

        distributed.global_state.client.wait_at_barrier(f"arl_jax_{next(_barriers)}", timeout_s * 1000)


def any_process(*flags: bool) -> tuple[bool, ...]:
    """Each flag, true where it is true on any process: a decision every process must take alike
    (whether to stop, to save), made from what each saw on its own (a signal, its clock)."""
    if jax.process_count() == 1:
        return tuple(bool(f) for f in flags)
    from jax.experimental import multihost_utils

    barrier()
    seen = np.asarray(multihost_utils.process_allgather(np.asarray(flags, np.int32)))
    return tuple(bool(f) for f in seen.reshape(jax.process_count(), len(flags)).any(axis=0))


def from_process_zero(value: int) -> int:
    """Process 0's ``value`` on every process: a choice from a measurement (the CPU's speed) that
    each process would make differently, while all must compile the same programs."""
    if jax.process_count() == 1:
        return value
    from jax.experimental import multihost_utils

    barrier()
    return int(multihost_utils.broadcast_one_to_all(np.int32(value)))


def to_host(tree):
    """Every array of ``tree`` as numpy on this host, gathered across devices (and processes)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        barrier()
        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)
