"""Random network distillation: the reset policy's novelty reward."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from brax.training.acme import running_statistics, specs
from flax import struct

from arl_jax.config import RNDConfig
from arl_jax.networks import MLP


@struct.dataclass
class RNDState:
    target_params: dict  # fixed random f(s)
    predictor_params: dict  # trained f_hat(s)
    opt_state: optax.OptState
    bonus_stats: running_statistics.RunningStatisticsState  # of the raw bonus, for its std


class RND:
    """Bonus ||f_hat(s) - f(s)||^2; the reward divides it by its running standard deviation."""

    def __init__(self, obs_size: int, cfg: RNDConfig, dtype=jnp.float32):
        self.cfg = cfg
        self.obs_size = obs_size
        self.target = MLP(cfg.hidden_sizes, cfg.embedding_size, dtype)
        self.predictor = MLP(cfg.hidden_sizes, cfg.embedding_size, dtype)
        self.optimizer = optax.adam(cfg.learning_rate)

    def init(self, key: jax.Array) -> RNDState:
        key_target, key_predictor = jax.random.split(key)
        obs = jnp.zeros((1, self.obs_size))
        predictor_params = self.predictor.init(key_predictor, obs)
        return RNDState(
            target_params=self.target.init(key_target, obs),
            predictor_params=predictor_params,
            opt_state=self.optimizer.init(predictor_params),
            bonus_stats=running_statistics.init_state(specs.Array((), jnp.float32)),
        )

    def _error(self, predictor_params, target_params, obs: jax.Array) -> jax.Array:
        target = jax.lax.stop_gradient(self.target.apply(target_params, obs))
        return jnp.sum((self.predictor.apply(predictor_params, obs) - target) ** 2, axis=-1)

    def bonus(self, state: RNDState, obs: jax.Array) -> jax.Array:
        """Raw prediction error per state, ``[...]``."""
        return self._error(state.predictor_params, state.target_params, obs)

    def reward(self, state: RNDState, next_obs: jax.Array, record: jax.Array):
        """Normalised intrinsic reward of one state; folds its bonus into the running std if ``record``."""
        bonus = self.bonus(state, next_obs)
        # Brax's update with weight 0 divides 0 by 0 before the first recorded bonus: select instead.
        updated = running_statistics.update(state.bonus_stats, bonus[None])
        stats = jax.tree.map(lambda new, old: jnp.where(record, new, old), updated, state.bonus_stats)
        # Until two bonuses are recorded the variance is zero; divide by one then.
        std = jnp.where(stats.summed_variance > 0, stats.std, 1.0)
        return bonus / std, state.replace(bonus_stats=stats), bonus

    def update(self, state: RNDState, obs: jax.Array):
        """One Adam step of the predictor on a batch of visited states."""

        def loss_fn(params):
            return jnp.mean(self._error(params, state.target_params, obs))

        loss, grads = jax.value_and_grad(loss_fn)(state.predictor_params)
        updates, opt_state = self.optimizer.update(grads, state.opt_state)
        params = optax.apply_updates(state.predictor_params, updates)
        return state.replace(predictor_params=params, opt_state=opt_state), {"loss": loss}
