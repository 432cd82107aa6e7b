"""Random network distillation: the reset policy's novelty reward."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import optax
from flax import struct

from arl_jax.config import RNDConfig
from arl_jax.learners.networks import MLP
from arl_jax.scopes import step_scope
from arl_jax.trees import select_tree


@struct.dataclass
class BonusMoments:
    """Mean and variance of the recorded bonuses: exact over the first ``window``, then exponentially
    weighted with decay 1 - 1/window (exact over all of them without a window)."""

    count: jax.Array  # () int32, bonuses recorded
    mean: jax.Array  # () float32
    variance: jax.Array  # () float32

    @classmethod
    def zeros(cls) -> BonusMoments:
        return cls(jnp.zeros((), jnp.int32), jnp.zeros((), jnp.float32), jnp.zeros((), jnp.float32))

    def add(self, bonus: jax.Array, window: int | None) -> BonusMoments:
        rate = 1.0 / (self.count + 1).astype(jnp.float32)
        if window is not None:
            rate = jnp.maximum(rate, 1.0 / window)
        delta = bonus - self.mean
        return BonusMoments(
            count=self.count + 1,
            mean=self.mean + rate * delta,
            variance=(1.0 - rate) * (self.variance + rate * delta**2),
        )

    def std(self) -> jax.Array:
        """The standard deviation; 1 until it is positive (fewer than two distinct bonuses)."""
        return jnp.where(self.variance > 0, jnp.sqrt(self.variance), 1.0)


@struct.dataclass
class RNDState:
    target_params: dict  # fixed random f(s)
    predictor_params: dict  # trained f_hat(s)
    opt_state: optax.OptState
    bonus_stats: BonusMoments  # of the raw bonus, for its std


class RND:
    """Bonus ||f_hat(s) - f(s)||^2; the reward divides it by the standard deviation of the bonuses
    recorded (cfg.reward_scale: over the recent ones, over all, or not at all)."""

    def __init__(self, obs_size: int, cfg: RNDConfig, dtype=jnp.float32, moment_dtype=jnp.float32):
        self.cfg = cfg
        self.obs_size = obs_size
        self.target = MLP(cfg.hidden_sizes, cfg.embedding_size, dtype)
        self.predictor = MLP(cfg.hidden_sizes, cfg.embedding_size, dtype)
        self.optimizer = optax.adam(cfg.learning_rate, mu_dtype=moment_dtype)

    def init(self, key: jax.Array) -> RNDState:
        key_target, key_predictor = jax.random.split(key)
        obs = jnp.zeros((1, self.obs_size))
        predictor_params = self.predictor.init(key_predictor, obs)
        return RNDState(
            target_params=self.target.init(key_target, obs),
            predictor_params=predictor_params,
            opt_state=self.optimizer.init(predictor_params),
            bonus_stats=BonusMoments.zeros(),
        )

    def _error(self, predictor_params, target_params, obs: jax.Array) -> jax.Array:
        target = jax.lax.stop_gradient(self.target.apply(target_params, obs))
        return _squared_error(self.predictor.apply(predictor_params, obs), target)

    def bonus(self, state: RNDState, obs: jax.Array) -> jax.Array:
        """Raw prediction error per state, ``[...]``."""
        return self._error(state.predictor_params, state.target_params, obs)

    def reward(self, state: RNDState, next_obs: jax.Array, record: jax.Array):
        """Intrinsic reward of one state; folds its bonus into the statistics if ``record``."""
        bonus = self.bonus(state, next_obs)
        window = self.cfg.std_window if self.cfg.reward_scale == "recent" else None
        recorded = state.bonus_stats.add(bonus, window)
        stats = select_tree(record, recorded, state.bonus_stats)
        reward = bonus if self.cfg.reward_scale == "raw" else bonus / stats.std()
        return reward, state.replace(bonus_stats=stats), bonus

    @step_scope("rnd_update")
    def update(self, state: RNDState, obs: jax.Array):
        """One Adam step of the predictor on a batch of visited states."""

        def loss_fn(params):
            return jnp.mean(self._error(params, state.target_params, obs))

        loss, grads = jax.value_and_grad(loss_fn)(state.predictor_params)
        updates, opt_state = self.optimizer.update(grads, state.opt_state)
        params = optax.apply_updates(state.predictor_params, updates)
        return state.replace(predictor_params=params, opt_state=opt_state), {"loss": loss}


def _squared_error(prediction: jax.Array, target: jax.Array) -> jax.Array:
    return jnp.sum((prediction - target) ** 2, axis=-1)
