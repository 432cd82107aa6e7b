"""Soft actor-critic with a fixed temperature: init, act, update as pure functions."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import optax
from flax import struct

from arl_jax.config import SACConfig
from arl_jax.learners.networks import Actor, TwinCritic, sample_tanh_gaussian
from arl_jax.scopes import step_scope


@struct.dataclass
class Transition:
    """A batch of transitions. ``terminal`` is 1 only at a true task terminal."""

    obs: jax.Array  # [B, obs_dim]
    action: jax.Array  # [B, act_dim]
    reward: jax.Array  # [B]
    next_obs: jax.Array  # [B, obs_dim]
    terminal: jax.Array  # [B]


@struct.dataclass
class SACHyper:
    """The hyperparameters an update reads, as arrays: one compiled update serves either role
    (the trainer selects the acting role's per seed)."""

    learning_rate: jax.Array
    alpha: jax.Array
    discount: jax.Array
    tau: jax.Array
    entropy_backup: jax.Array  # 1.0: entropy bonus in the critic's target, 0.0: none
    target_max: jax.Array  # the TD target's upper clip (inf: none)


@struct.dataclass
class SACState:
    actor_params: dict
    critic_params: dict
    target_critic_params: dict
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState


class SAC:
    """Static parts of one SAC learner (networks, optimisers, hyperparameters)."""

    def __init__(
        self,
        obs_size: int,
        action_size: int,
        cfg: SACConfig,
        dtype=jnp.float32,
        entropy_backup: bool = True,
        moment_dtype=jnp.float32,
    ):
        """``entropy_backup`` applies where ``cfg.entropy_backup`` is unset (the caller's default);
        ``moment_dtype`` stores Adam's first moment."""
        self.cfg = cfg
        self.dtype = dtype
        self.entropy_backup = entropy_backup if cfg.entropy_backup is None else cfg.entropy_backup
        self.obs_size = obs_size
        self.action_size = action_size
        self.alpha = cfg.alpha * (2.0 / action_size if cfg.scale_alpha_by_action_size else 1.0)
        self.actor = Actor(cfg.hidden_sizes, action_size, dtype)
        self.critic = TwinCritic(cfg.hidden_sizes, dtype)
        # Adam's moments here; the learning rate is applied in update, so it may be a traced value.
        self.optimizer = optax.scale_by_adam(b1=cfg.adam_b1, b2=cfg.adam_b2, mu_dtype=moment_dtype)

    def hyper(self) -> SACHyper:
        cfg = self.cfg
        return SACHyper(
            learning_rate=jnp.float32(cfg.learning_rate),
            alpha=jnp.float32(self.alpha),
            discount=jnp.float32(cfg.discount),
            tau=jnp.float32(cfg.tau),
            entropy_backup=jnp.float32(self.entropy_backup),
            target_max=jnp.float32(self.target_bound() if cfg.clip_target else jnp.inf),
        )

    def target_bound(self) -> float:
        """The most a discounted return can be with a reward of at most 1 a step and the entropy
        bonus of a tanh-squashed policy, whose entropy is at most action_size * log 2 (uniform on
        [-1, 1]^d); inf without discounting."""
        cfg = self.cfg
        per_step = 1.0 + self.alpha * float(self.entropy_backup) * self.action_size * math.log(2.0)
        return per_step / (1.0 - cfg.discount) if cfg.discount < 1.0 else math.inf

    def init(self, key: jax.Array) -> SACState:
        key_actor, key_critic = jax.random.split(key)
        obs = jnp.zeros((1, self.obs_size))
        action = jnp.zeros((1, self.action_size))
        actor_params = self.actor.init(key_actor, obs)
        critic_params = self.critic.init(key_critic, obs, action)
        return SACState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=critic_params,
            actor_opt_state=self.optimizer.init(actor_params),
            critic_opt_state=self.optimizer.init(critic_params),
        )

    def sample_action(self, actor_params, obs: jax.Array, key: jax.Array) -> jax.Array:
        return self.sample_with_logp(actor_params, obs, key)[0]

    def sample_with_logp(self, actor_params, obs: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        """An action of the stochastic policy and its log-probability."""
        mean, log_std = self.actor.apply(actor_params, obs)
        return sample_tanh_gaussian(mean, log_std, key)

    def deterministic_action(self, actor_params, obs: jax.Array) -> jax.Array:
        mean, _ = self.actor.apply(actor_params, obs)
        return jnp.tanh(mean)

    def q_value(self, critic_params, obs: jax.Array, action: jax.Array) -> jax.Array:
        """The smaller of the twin critics' values."""
        return jnp.min(self.critic.apply(critic_params, obs, action), axis=0)

    def td_target(self, state: SACState, batch: Transition, key: jax.Array, hyper: SACHyper) -> jax.Array:
        """The critics' regression target ``[B]``: r + gamma (1 - terminal) (min Q_target(s', a') -
        alpha log pi(a'|s')), a' ~ pi(.|s') drawn with ``key``, clipped to ``hyper.target_max``."""
        return self._td_target_and_clipped(state, batch, key, hyper)[0]

    def _td_target_and_clipped(self, state: SACState, batch: Transition, key: jax.Array, hp: SACHyper):
        """``td_target`` and where its clip applied ``[B]``."""
        mean, log_std = self.actor.apply(state.actor_params, batch.next_obs)
        next_action, next_logp = sample_tanh_gaussian(mean, log_std, key)
        next_qs = self.critic.apply(state.target_critic_params, batch.next_obs, next_action)
        next_q = jnp.min(next_qs, axis=0) - hp.entropy_backup * hp.alpha * next_logp
        target = batch.reward + hp.discount * (1.0 - batch.terminal) * next_q
        clipped = target > hp.target_max
        return jax.lax.stop_gradient(jnp.minimum(target, hp.target_max)), clipped

    def update(self, state: SACState, batch: Transition, key: jax.Array, hyper: SACHyper | None = None):
        """One gradient step of critics then actor (against the new critics), then the Polyak target
        update, with ``hyper`` (default: this learner's config)."""
        hp = self.hyper() if hyper is None else hyper
        key_next, key_pi = jax.random.split(key)

        def step(params, grads, opt_state):
            direction, opt_state = self.optimizer.update(grads, opt_state)
            return jax.tree.map(lambda p, d: p - hp.learning_rate * d, params, direction), opt_state

        with step_scope("critic"):
            target, clipped = self._td_target_and_clipped(state, batch, key_next, hp)

            def critic_loss_fn(params):
                q = self.critic.apply(params, batch.obs, batch.action)
                return 0.5 * jnp.mean(jnp.sum((q - target) ** 2, axis=0)), q

            (critic_loss, q), critic_grads = jax.value_and_grad(critic_loss_fn, has_aux=True)(
                state.critic_params
            )
            critic_params, critic_opt_state = step(state.critic_params, critic_grads, state.critic_opt_state)

        with step_scope("actor"):

            def actor_loss_fn(params):
                mean, log_std = self.actor.apply(params, batch.obs)
                action, logp = sample_tanh_gaussian(mean, log_std, key_pi)
                q_pi = self.q_value(critic_params, batch.obs, action)
                return jnp.mean(hp.alpha * logp - q_pi), logp

            (actor_loss, logp), actor_grads = jax.value_and_grad(actor_loss_fn, has_aux=True)(
                state.actor_params
            )
            actor_params, actor_opt_state = step(state.actor_params, actor_grads, state.actor_opt_state)

        with step_scope("target"):
            target_critic_params = optax.incremental_update(critic_params, state.target_critic_params, hp.tau)
        new_state = SACState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_critic_params=target_critic_params,
            actor_opt_state=actor_opt_state,
            critic_opt_state=critic_opt_state,
        )
        metrics = {
            "critic_loss": critic_loss,
            "actor_loss": actor_loss,
            "q": jnp.mean(q),
            "entropy": -jnp.mean(logp),
            "target_clipped": jnp.mean(clipped.astype(jnp.float32)),
        }
        return new_state, metrics
