"""Seeds spread over devices with JAX's own sharding: a one-axis ``seed`` mesh.

Seeds are independent, so each device runs the vmapped step on its own slice of the seed axis
(``shard_map``) and nothing but logged metrics ever leaves a device. Every leaf of the
TrainState, and of every per-seed output, is sharded along its leading (seed) axis.

Across hosts, :func:`initialize_distributed` calls ``jax.distributed.initialize`` first; the
mesh then spans every host's devices, and only process 0 writes logs and checkpoints metadata.
"""

from __future__ import annotations

import itertools
import os
import socket
import sys
import time

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from arl_jax.config import ConfigError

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


def initialize_distributed(
    coordinator: str | None = None,
    num_processes: int | None = None,
    process_id: int | None = None,
    timeout_s: int = 60,
) -> bool:
    """``jax.distributed.initialize`` for a multi-host run, from arguments or the environment
    (``ARL_COORDINATOR``, ``ARL_NUM_PROCESSES``, ``ARL_PROCESS_ID``). Returns False (and does
    nothing) when no coordinator is given: a single-host run. A process other than 0 first waits
    at most ``timeout_s`` for the coordinator's port to accept a connection, and raises
    ``ConfigError`` naming it if it never does (JAX's own wait ends in a native abort)."""
    coordinator = coordinator or os.environ.get("ARL_COORDINATOR")
    num_processes = num_processes if num_processes is not None else _env_int("ARL_NUM_PROCESSES")
    process_id = process_id if process_id is not None else _env_int("ARL_PROCESS_ID")
    check_processes(coordinator, num_processes, process_id)
    if not coordinator:
        return False
    if process_id != 0:
        wait_for_coordinator(coordinator, process_id, timeout_s)
    jax.distributed.initialize(
        coordinator_address=coordinator,
        num_processes=num_processes,
        process_id=process_id,
        initialization_timeout=timeout_s,
    )
    return True


def _env_int(name: str) -> int | None:
    value = os.environ.get(name)
    try:
        return None if value is None else int(value)
    except ValueError:
        raise ConfigError(f"{name} must be an integer, got {value!r}") from None


def check_processes(coordinator: str | None, num_processes: int | None, process_id: int | None) -> None:
    """ConfigError for a multi-host setting that cannot work (checked before anything compiles)."""
    if not coordinator:
        if num_processes is not None or process_id is not None:
            raise ConfigError(
                "--num-processes and --process-id need --coordinator HOST:PORT (process 0's address)"
            )
        return
    host, _, port = coordinator.rpartition(":")
    if not host or not port.isdigit():
        raise ConfigError(f"--coordinator must be HOST:PORT, got {coordinator!r}")
    if num_processes is None or process_id is None:
        raise ConfigError(
            "--coordinator needs --num-processes N and --process-id I (0 on the coordinator's host)"
        )
    if num_processes < 1 or not 0 <= process_id < num_processes:
        raise ConfigError(
            f"--process-id must lie in [0, --num-processes), got {process_id} of {num_processes}"
        )


def wait_for_coordinator(coordinator: str, process_id: int, timeout_s: float) -> None:
    """Return once ``coordinator`` (HOST:PORT) accepts a TCP connection; ConfigError after
    ``timeout_s`` seconds of refusals or silence."""
    host, _, port = coordinator.rpartition(":")
    deadline = time.monotonic() + timeout_s
    while True:
        left = deadline - time.monotonic()
        try:
            with socket.create_connection((host, int(port)), timeout=max(0.1, min(5.0, left))):
                return
        except OSError as e:
            if time.monotonic() + 1.0 > deadline:
                raise ConfigError(
                    f"process {process_id}: the coordinator {coordinator} did not answer within "
                    f"{timeout_s:g} s ({e.strerror or e}); check that process 0 runs there with the same "
                    "--coordinator and that the port is reachable (firewall), or raise --coordinator-timeout"
                ) from None
            time.sleep(1.0)


_barriers = itertools.count()


def barrier(timeout_s: int = 3600) -> None:
    """Wait until every process gets here (a multi-host run; nothing on one process), through
    jax.distributed's coordination service. A collective over gloo gives up after 30 s, and one
    host may reach the next one minutes after another (its compile took longer)."""
    if jax.process_count() > 1:
        from jax._src import distributed  # the client behind jax.distributed; no public barrier

        distributed.global_state.client.wait_at_barrier(f"arl_jax_{next(_barriers)}", timeout_s * 1000)


def to_host(tree):
    """Every array of ``tree`` as numpy on this host, gathered across devices (and processes)."""
    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        barrier()
        return multihost_utils.process_allgather(tree, tiled=True)
    return jax.device_get(tree)
