"""What runs on the host beside the compiled step, shared by the runner and the benchmarks: the
versions a result was made with, a memory check before allocating, the on-device reduction of a
chunk's metrics, and compile-then-time of a jitted function (the kernels a program launches are
counted by benchmarks/kernels.py)."""

from __future__ import annotations

import platform
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import jax
import jax.numpy as jnp

from arl_jax import __version__
from arl_jax.config import ConfigError

if TYPE_CHECKING:
    from arl_jax.algorithm.trainer import Trainer


def versions() -> dict[str, str]:
    import flax
    import mujoco
    import optax

    return {
        "arl_jax": __version__,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "python": platform.python_version(),
    }


def available_memory(device: jax.Device) -> int | None:
    """Bytes a new allocation may take on ``device`` (None if unknown)."""
    if device.platform == "cpu":
        import psutil

        return psutil.virtual_memory().available
    stats = device.memory_stats() or {}
    if "bytes_limit" in stats:
        return stats["bytes_limit"] - stats.get("bytes_in_use", 0)
    return None


def check_memory(trainer: Trainer, device: jax.Device, n_devices: int = 1) -> None:
    """Fail before allocating when the train state cannot fit (each of ``n_devices`` holds its
    share): its exact size from the state's shapes (``Trainer.state_bytes``) and an estimate of the
    batch's temporaries (``Trainer.batch_bytes``), the batch, the buffers or the networks with their
    optimiser states named, whichever is what does not fit."""
    have = available_memory(device)
    if have is None:
        return
    budget = 0.8 * have
    state = trainer.state_bytes() / n_devices
    batch = trainer.batch_bytes() / n_devices
    free = f"{device.platform} has {have / 2**30:.1f} GiB free"
    if state + batch > budget and batch > state:
        raise ConfigError(
            f"a batch of {trainer.cfg.batch_size:,} needs about {batch / 2**30:,.1f} GiB of temporaries per "
            f"device ({trainer.n_seeds} seeds) but {free}; use a smaller batch_size or fewer seeds"
        )
    if state + batch <= budget:
        return
    buffers = trainer.buffer_bytes() / n_devices
    rest = state - buffers
    if rest > budget:
        raise ConfigError(
            f"the networks, their targets and optimiser states need {rest / 2**30:.1f} GiB per device "
            f"({trainer.n_seeds} seeds) but {free}; use smaller hidden_sizes or fewer seeds"
        )
    capacity = trainer.derived.buffer_capacity
    fits = int((budget - rest - batch) / buffers * capacity)
    smaller = f" or --set buffer.capacity={fits}" if fits >= trainer.derived.forward_steps else ""
    raise ConfigError(
        f"replay buffers need {buffers / 2**30:.1f} GiB per device ({trainer.n_seeds} seeds x 2 buffers x "
        f"{capacity:,} transitions) but {free}; use fewer seeds{smaller}".replace(",", "")
    )


def reduce_chunk(metrics: dict) -> dict:
    """Per seed, the sum and count of non-NaN values over the chunk's steps."""
    return {
        k: (jnp.nansum(v, axis=-1), jnp.sum(~jnp.isnan(v), axis=-1).astype(jnp.float32))
        for k, v in metrics.items()
    }


def compile_and_time(
    fn,
    args: tuple,
    repeats: int,
    between: Callable[[], None] | None = None,
    ready: Callable[[], None] | None = None,
):
    """Compile jitted ``fn`` for ``args``, call it once to warm up, then time ``repeats`` calls, each
    fed the previous call's first output (the donated state); ``between`` runs after each timed call
    (outside its timing), ``ready`` once before the first. Returns the compiled program, its compile
    seconds, the seconds of each timed call and the last outputs."""
    t0 = time.perf_counter()
    compiled = fn.lower(*args).compile()
    compile_s = time.perf_counter() - t0
    out = jax.block_until_ready(compiled(*args))  # first call: allocation and warm-up
    if ready is not None:
        ready()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = jax.block_until_ready(compiled(out[0]))
        times.append(time.perf_counter() - t0)
        if between is not None:
            between()
    return compiled, compile_s, times, out


def median(xs: list[float]) -> float:
    return sorted(xs)[len(xs) // 2]
