"""What runs on the host beside the compiled step, shared by the runner and the benchmarks: the
versions a result was made with, a memory check before allocating, the on-device reduction of a
chunk's metrics, compile-then-time of a jitted function, and the kernels a compiled program
launches."""

from __future__ import annotations

import platform
import re
import time
from collections import Counter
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


# HLO instructions that launch no kernel of their own (control flow is counted through its bodies).
_NO_KERNEL = {
    "parameter",
    "constant",
    "get-tuple-element",
    "tuple",
    "bitcast",
    "while",
    "conditional",
    "call",
    "after-all",
    "opt-barrier",
    "partition-id",
    "replica-id",
    "add-dependency",
}
_COMPUTATION = re.compile(r"^(?:ENTRY )?%?([\w.\-]+) .*\{$")
_INSTRUCTION = re.compile(r"^\s*(?:ROOT )?%?[\w.\-]+ = .*? ([\w\-]+)\((.*)$")


def kernel_launches(hlo_text: str) -> int:
    """Kernels one call of a compiled program launches, counted from its optimized HLO
    (``compiled.as_text()``): every instruction but the bookkeeping ones, a fusion as one, the body
    of a loop times its known trip count (once where XLA does not know it), the larger branch of a
    conditional. An estimate: a library call may launch several kernels, a copy none."""
    return sum(kernels_by_kind(hlo_text).values())


def kernels_by_kind(hlo_text: str) -> Counter[str]:
    """``kernel_launches`` split by what launches them: ``fusion:kLoop`` (and XLA's other fusion
    kinds; a custom fusion by its backend, such as ``fusion:__triton_gemm``), ``custom-call:TARGET``
    (a library call such as cuBLAS), else the instruction's name (``copy``, ``sort``...)."""
    return _count_kernels(hlo_text, _kind)


def kernels_by_scope(hlo_text: str, scopes: set[str]) -> Counter[str]:
    """``kernel_launches`` split by the named scopes (``jax.named_scope``) of the ops they compute:
    each kernel under the path of those of ``scopes`` that its op's name passes through, joined by
    ``/`` (``update_learners/critic``), or ``(other)``. A fusion counts under its root op's name."""

    def scope(_op: str, rest: str) -> str:
        name = re.search(r'op_name="([^"]*)"', rest)
        parts = [p for p in (name.group(1).split("/") if name else []) if p in scopes]
        return "/".join(parts) or "(other)"

    return _count_kernels(hlo_text, scope)


def _count_kernels(hlo_text: str, key) -> Counter[str]:
    """Kernels of the entry computation, each under ``key(op, rest of its line)`` (see
    ``kernel_launches`` for what counts and how loops and branches do)."""
    computations: dict[str, list[tuple[str, str]]] = {}
    entry, current = None, None
    for line in hlo_text.splitlines():
        if line.endswith("{") and (match := _COMPUTATION.match(line)):
            current = computations.setdefault(match.group(1), [])
            entry = match.group(1) if line.startswith("ENTRY") else entry
        elif current is not None and (match := _INSTRUCTION.match(line)):
            current.append((match.group(1), match.group(2)))

    def count(name: str) -> Counter[str]:
        total: Counter[str] = Counter()
        for op, rest in computations.get(name, []):
            if op == "while":
                trips = re.search(r'"known_trip_count":\{"n":"(\d+)"', rest)
                body = count(re.search(r"body=%?([\w.\-]+)", rest).group(1))
                total.update({k: v * (int(trips.group(1)) if trips else 1) for k, v in body.items()})
            elif op == "conditional":
                branches = re.findall(r"%([\w.\-]+)", rest.split("computations=")[-1])
                counts = [count(b) for b in branches if b in computations]
                total.update(max(counts, key=lambda c: sum(c.values()), default=Counter()))
            elif op == "call":
                total.update(count(re.search(r"to_apply=%?([\w.\-]+)", rest).group(1)))
            elif op not in _NO_KERNEL:
                total[key(op, rest)] += 1
        return total

    return count(entry) if entry else Counter()


def _kind(op: str, rest: str) -> str:
    if op == "custom-call":
        target = re.search(r'custom_call_target="([^"]+)"', rest)
        return f"custom-call:{target.group(1) if target else '?'}"
    if op == "fusion":
        backend = re.search(r'"fusion_backend_config":\{"kind":"([^"]+)"', rest)
        kind = re.search(r"kind=(k\w+)", rest)
        return f"fusion:{backend.group(1) if backend else kind.group(1) if kind else '?'}"
    return op
