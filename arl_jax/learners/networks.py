"""Flax modules: MLP, tanh-Gaussian actor, twin critic, RND nets, discriminator.

``dtype`` is the dtype of a module's matmuls and activations; parameters are always float32 and
outputs are returned as float32, so losses, targets and optimiser state never see bfloat16.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN = -5.0
LOG_STD_MAX = 2.0


class MLP(nn.Module):
    """ReLU hidden layers, then a linear output layer."""

    hidden_sizes: Sequence[int]
    out_size: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_sizes:
            x = nn.relu(nn.Dense(width, dtype=self.dtype)(x))
        return nn.Dense(self.out_size, dtype=self.dtype)(x).astype(jnp.float32)


class Actor(nn.Module):
    """Gaussian policy head: returns (mean, log_std), each ``[..., action_size]``."""

    hidden_sizes: Sequence[int]
    action_size: int
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        out = MLP(self.hidden_sizes, 2 * self.action_size, self.dtype)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class TwinCritic(nn.Module):
    """Two independent Q networks evaluated as one batched call: ``[2, ...]``."""

    hidden_sizes: Sequence[int]
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        twin = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=2,
        )
        return twin(self.hidden_sizes, 1, self.dtype)(jnp.concatenate([obs, action], axis=-1))[..., 0]


class StateActionScore(nn.Module):
    """A scalar logit of (state, action): the success discriminator before its sigmoid."""

    hidden_sizes: Sequence[int]
    dtype: Any = jnp.float32

    @nn.compact
    def __call__(self, obs: jax.Array, action: jax.Array) -> jax.Array:
        return MLP(self.hidden_sizes, 1, self.dtype)(jnp.concatenate([obs, action], axis=-1))[..., 0]


def sample_tanh_gaussian(mean: jax.Array, log_std: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A reparameterised sample squashed by tanh, and its log-probability."""
    std = jnp.exp(log_std)
    noise = jax.random.normal(key, mean.shape)
    pre_tanh = mean + std * noise
    action = jnp.tanh(pre_tanh)
    gaussian_logp = -0.5 * noise**2 - log_std - 0.5 * jnp.log(2 * jnp.pi)
    # log |d tanh(u)/du| = 2 (log 2 - u - softplus(-2u)), stable for large |u|.
    log_det = 2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))
    return action, jnp.sum(gaussian_logp - log_det, axis=-1)
