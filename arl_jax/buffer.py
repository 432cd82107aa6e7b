"""On-device ring buffer of transitions, with trial ids and relabeled success labels.

All functions are for one seed (vmap them). Writes are in place (a one-row
scatter), so a full buffer never moves its memory.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from arl_jax.sac import Transition
from arl_jax.scopes import step_scope

UNLABELLED = -1.0


@struct.dataclass
class Buffer:
    obs: jax.Array  # [C, obs_dim]
    action: jax.Array  # [C, act_dim]
    reward: jax.Array  # [C]
    next_obs: jax.Array  # [C, obs_dim], as observed before any reset or phase switch
    terminal: jax.Array  # [C], 1.0 only where the task was solved
    trial: jax.Array  # [C] int32, the trial a forward transition belongs to
    label: jax.Array  # [C], the trial's final success (0/1), UNLABELLED until it ends
    ptr: jax.Array  # () int32, next slot to write
    size: jax.Array  # () int32, filled slots

    @property
    def capacity(self) -> int:
        return self.reward.shape[-1]


def init(capacity: int, obs_size: int, action_size: int) -> Buffer:
    return Buffer(
        obs=jnp.zeros((capacity, obs_size), jnp.float32),
        action=jnp.zeros((capacity, action_size), jnp.float32),
        reward=jnp.zeros((capacity,), jnp.float32),
        next_obs=jnp.zeros((capacity, obs_size), jnp.float32),
        terminal=jnp.zeros((capacity,), jnp.float32),
        trial=jnp.zeros((capacity,), jnp.int32),
        label=jnp.full((capacity,), UNLABELLED, jnp.float32),
        ptr=jnp.zeros((), jnp.int32),
        size=jnp.zeros((), jnp.int32),
    )


def nbytes(capacity: int, obs_size: int, action_size: int) -> int:
    """Bytes one buffer of this shape occupies."""
    return 4 * capacity * (2 * obs_size + action_size + 4)


def add(buf: Buffer, tr: Transition, trial: jax.Array, write: jax.Array) -> Buffer:
    """Write one transition at ``ptr`` if ``write``; otherwise leave the buffer as it is.

    The row at ``ptr`` is rewritten with its own contents when not writing, so
    a full ring never loses its oldest transition to a skipped write.
    """
    i = buf.ptr

    def put(column, value):
        return column.at[i].set(jnp.where(write, value, column[i]))

    new = buf.replace(
        obs=put(buf.obs, tr.obs),
        action=put(buf.action, tr.action),
        reward=put(buf.reward, tr.reward),
        next_obs=put(buf.next_obs, tr.next_obs),
        terminal=put(buf.terminal, tr.terminal),
        trial=put(buf.trial, trial),
        label=put(buf.label, jnp.float32(UNLABELLED)),
    )
    step = write.astype(jnp.int32)
    return new.replace(
        ptr=(buf.ptr + step) % buf.capacity,
        size=jnp.minimum(buf.size + step, buf.capacity),
    )


def relabel(
    buf: Buffer, start: jax.Array, length: jax.Array, label: jax.Array, apply: jax.Array, window: int
) -> Buffer:
    """Give the ``length`` transitions written from slot ``start`` on the label ``label``.

    A trial's forward transitions are contiguous in the forward buffer and at
    most ``window`` (T_forward) long, so a fixed window of slots covers it.
    """
    offsets = jnp.arange(window)
    slots = (start + offsets) % buf.capacity
    mask = apply & (offsets < length)
    values = jnp.where(mask, label.astype(jnp.float32), buf.label[slots])
    return buf.replace(label=buf.label.at[slots].set(values))


@step_scope("sample_batch")
def sample(buf: Buffer, key: jax.Array, batch_size: int) -> tuple[Transition, jax.Array]:
    """A uniform batch of filled slots, and their labels ``[B]``."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    batch = Transition(
        obs=buf.obs[index],
        action=buf.action[index],
        reward=buf.reward[index],
        next_obs=buf.next_obs[index],
        terminal=buf.terminal[index],
    )
    return batch, buf.label[index]
