"""Named scopes of the training step, so the compiled program says which stage launched each
kernel (``benchmarks/kernels.py``). ``step_scope(name)`` is ``jax.named_scope(name)`` that also
records the name in ``NAMES``: the set to count by is whatever the code actually names, recorded
when a decorated function is defined or a ``with`` block is traced (both before any program that
holds it is compiled)."""

from __future__ import annotations

import jax

NAMES: set[str] = set()


def step_scope(name: str):
    NAMES.add(name)
    return jax.named_scope(name)
