"""A multi-host run's start: ``jax.distributed.initialize`` from the command line's flags or the
environment, checked before anything compiles (docs/multi_host.md)."""

from __future__ import annotations

import os
import socket
import time

import jax

from arl_jax.config import ConfigError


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
