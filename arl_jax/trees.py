"""Small pytree helpers shared by the trainer and the benchmarks."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def select_tree(pred: jax.Array, new, old):
    """``new`` where ``pred`` else ``old``, leaf by leaf (a scalar predicate)."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), new, old)


def merge_seeds(tree):
    """Every leaf's seed and episode axes ``[seeds, E, ...]`` as one ``[seeds * E, ...]``: all seeds'
    episodes one batch for the env (``evaluation.evaluate``)."""
    return jax.tree.map(lambda x: x.reshape(x.shape[0] * x.shape[1], *x.shape[2:]), tree)


def split_seeds(tree, seeds: int):
    """The inverse of :func:`merge_seeds`."""
    return jax.tree.map(lambda x: x.reshape(seeds, x.shape[0] // seeds, *x.shape[1:]), tree)
