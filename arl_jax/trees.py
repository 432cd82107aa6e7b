"""Small pytree helpers shared by the trainer and the benchmarks."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def select_tree(pred: jax.Array, new, old):
    """``new`` where ``pred`` else ``old``, leaf by leaf (a scalar predicate)."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), new, old)
