"""The success discriminator C(s, a): probability that the forward policy solves the task."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from arl_jax.config import DiscriminatorConfig
from arl_jax.learners.networks import StateActionScore
from arl_jax.scopes import step_scope


@struct.dataclass
class DiscriminatorState:
    params: dict
    opt_state: optax.OptState


class Discriminator:
    """Binary cross-entropy on relabeled forward transitions, optimised with RMSprop."""

    def __init__(self, obs_size: int, action_size: int, cfg: DiscriminatorConfig, dtype=jnp.float32):
        self.cfg = cfg
        self.obs_size = obs_size
        self.action_size = action_size
        self.net = StateActionScore(cfg.hidden_sizes, dtype)
        self.optimizer = optax.rmsprop(cfg.learning_rate)

    def init(self, key: jax.Array) -> DiscriminatorState:
        params = self.net.init(key, jnp.zeros((1, self.obs_size)), jnp.zeros((1, self.action_size)))
        return DiscriminatorState(params=params, opt_state=self.optimizer.init(params))

    def _action(self, action: jax.Array) -> jax.Array:
        """The action C reads: zeros where it reads the state alone (``disc.inputs=state``)."""
        return jnp.zeros_like(action) if self.cfg.inputs == "state" else action

    def prob(self, state: DiscriminatorState, obs: jax.Array, action: jax.Array) -> jax.Array:
        """C(s, a) in [0, 1] (C(s) with ``disc.inputs=state``)."""
        return jax.nn.sigmoid(self.net.apply(state.params, obs, self._action(action)))

    @step_scope("disc_update")
    def update(
        self,
        state: DiscriminatorState,
        obs: jax.Array,
        action: jax.Array,
        label: jax.Array,
        weight: jax.Array,
    ):
        """One RMSprop step on the weighted mean BCE; weight 0 drops a sample (unfinished trial)."""

        action = self._action(action)

        def loss_fn(params):
            logits = self.net.apply(params, obs, action)
            total = jnp.maximum(jnp.sum(weight), 1.0)
            return jnp.sum(weight * optax.sigmoid_binary_cross_entropy(logits, label)) / total, logits

        (loss, logits), grads = jax.value_and_grad(loss_fn, has_aux=True)(state.params)
        updates, opt_state = self.optimizer.update(grads, state.opt_state)
        params = optax.apply_updates(state.params, updates)
        total = jnp.maximum(jnp.sum(weight), 1.0)
        accuracy = jnp.sum(weight * ((logits > 0) == (label > 0.5))) / total
        metrics = {"loss": loss, "accuracy": accuracy, "labelled_fraction": jnp.mean(weight)}
        return DiscriminatorState(params=params, opt_state=opt_state), metrics
