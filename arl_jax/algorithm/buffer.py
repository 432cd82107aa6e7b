"""On-device ring buffer of transitions, with trial ids and relabeled success labels.

All functions are for one seed (vmap them). Writes are in place (a one-row
scatter), so a full buffer never moves its memory.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from arl_jax.learners.sac import Transition
from arl_jax.scopes import step_scope

UNLABELLED = -1.0


# A transition's columns in a buffer row, in order; the one-number ones read back as ``[C]``.
COLUMNS = ("obs", "action", "reward", "next_obs", "terminal", "trial", "step", "label", "decisive")
SCALARS = ("reward", "terminal", "trial", "step", "label", "decisive")


@struct.dataclass
class Buffer:
    """One float32 row per transition, so a write is one scatter and a batch one gather (a field per
    array took one kernel each on a GPU). The fields are views of the rows' columns."""

    rows: jax.Array  # [C, 2 * obs_dim + act_dim + 4]: the COLUMNS side by side
    ptr: jax.Array  # () int32, next slot to write
    size: jax.Array  # () int32, filled slots
    obs_size: int = struct.field(pytree_node=False)

    @property
    def capacity(self) -> int:
        return self.rows.shape[-2]

    def span(self, name: str) -> slice:
        """Where column ``name`` lies in a row."""
        action_size = self.rows.shape[-1] - 2 * self.obs_size - len(SCALARS)
        begin = 0
        for column in COLUMNS:
            width = 1 if column in SCALARS else action_size if column == "action" else self.obs_size
            if column == name:
                return slice(begin, begin + width)
            begin += width
        raise KeyError(name)

    def column(self, name: str) -> jax.Array:
        values = self.rows[..., self.span(name)]
        return values[..., 0] if name in SCALARS else values

    obs = property(lambda self: self.column("obs"))  # [C, obs_dim]
    action = property(lambda self: self.column("action"))  # [C, act_dim]
    reward = property(lambda self: self.column("reward"))  # [C]
    next_obs = property(lambda self: self.column("next_obs"))  # [C, obs_dim], before any reset or switch
    terminal = property(lambda self: self.column("terminal"))  # [C], 1.0 only where the task was solved
    trial = property(lambda self: self.column("trial").astype(jnp.int32))  # [C], the forward trial's id
    step = property(lambda self: self.column("step").astype(jnp.int32))  # [C], step in its trial (0: first)
    label = property(lambda self: self.column("label"))  # [C], the trial's c_T (0/1); UNLABELLED: running
    # [C], how many of its trial's first steps decided it (up to and including its first step into the
    # goal; all of them if it never got there), set with the label
    decisive = property(lambda self: self.column("decisive").astype(jnp.int32))


def init(capacity: int, obs_size: int, action_size: int) -> Buffer:
    rows = jnp.zeros((capacity, 2 * obs_size + action_size + len(SCALARS)), jnp.float32)
    empty = Buffer(rows=rows, ptr=jnp.zeros((), jnp.int32), size=jnp.zeros((), jnp.int32), obs_size=obs_size)
    return empty.replace(rows=rows.at[:, empty.span("label")].set(UNLABELLED))


def nbytes(capacity: int, obs_size: int, action_size: int) -> int:
    """Bytes one buffer of this shape occupies."""
    return 4 * capacity * (2 * obs_size + action_size + len(SCALARS))


def add(buf: Buffer, tr: Transition, trial: jax.Array, write: jax.Array, step: jax.Array | int = 0) -> Buffer:
    """Write one transition, the ``step``-th of trial ``trial``, at ``ptr`` if ``write``; otherwise
    leave the buffer as it is.

    A skipped write goes to a slot past the end, which the scatter drops (no read of the old row:
    one kernel on a GPU, not two), so a full ring never loses its oldest transition to it. Trial
    ids and steps are stored as float32: exact up to 2**24.
    """
    i = buf.ptr
    scalars = [tr.terminal, trial, step, UNLABELLED, 0]
    row = jnp.concatenate(
        [
            tr.obs,
            tr.action,
            jnp.stack([tr.reward]),
            tr.next_obs,
            jnp.stack([jnp.asarray(x, jnp.float32) for x in scalars]),
        ]
    ).astype(jnp.float32)
    advance = write.astype(jnp.int32)
    return buf.replace(
        rows=buf.rows.at[jnp.where(write, i, buf.capacity)].set(row, mode="drop"),
        ptr=(buf.ptr + advance) % buf.capacity,
        size=jnp.minimum(buf.size + advance, buf.capacity),
    )


def relabel(
    buf: Buffer, start: jax.Array, length: jax.Array, label: jax.Array, apply: jax.Array, window: int
) -> Buffer:
    """Give the ``length`` transitions written from slot ``start`` on the label ``label``, and the
    count of them that decided the trial (``decisive``).

    A trial's forward transitions are contiguous in the forward buffer and at
    most ``window`` (T_forward) long, so a fixed window of slots covers it.
    """
    offsets = jnp.arange(window)
    slots = (start + offsets) % buf.capacity
    mask = apply & (offsets < length)
    reward, label_at = buf.span("reward").start, buf.span("label").start
    in_goal = mask & (buf.rows[slots, reward] > 0.0)
    decisive = jnp.where(jnp.any(in_goal), jnp.argmax(in_goal) + 1, length).astype(jnp.float32)
    new = jnp.stack([label.astype(jnp.float32), decisive])
    columns = jnp.asarray([label_at, buf.span("decisive").start])
    # Slots outside the trial go past the end, where the scatter drops them.
    targets = jnp.where(mask, slots, buf.capacity)
    values = jnp.broadcast_to(new, (window, 2))
    return buf.replace(rows=buf.rows.at[targets[:, None], columns].set(values, mode="drop"))


@step_scope("sample_labelled")
def sample_labelled(
    buf: Buffer, key: jax.Array, batch_size: int, end: jax.Array, window: int, by_trial: bool
) -> tuple[Transition, jax.Array, jax.Array]:
    """A batch for the discriminator from the labelled transitions, the filled slots before ``end``
    (the running trial's first slot, or ``ptr`` between trials): its transitions, labels ``[B]``
    and weights ``[B]`` (0 where nothing is labelled yet).

    ``window`` > 0 draws only from the newest ``window`` of them (0: from all). ``by_trial`` moves
    each drawn transition to a uniform one of its trial's decisive steps (up to and including its
    first step into the goal), so the steps a successful trial spends sitting in the goal do not
    outnumber the steps that decided it: each trial then weighs as its length, the same for all
    under Algorithm 1's fixed-length trials. Without either, each labelled transition has the same
    chance, as ``sample`` gives the forward batch.
    """
    key_slot, key_step = jax.random.split(key)
    labelled = buf.size - (buf.ptr - end) % buf.capacity
    pool = jnp.minimum(labelled, window) if window > 0 else labelled
    back = jax.random.randint(key_slot, (batch_size,), 0, jnp.maximum(pool, 1))
    slot = (end - 1 - back) % buf.capacity
    if by_trial:
        rows = buf.rows[slot]
        first = slot - rows[:, buf.span("step").start].astype(jnp.int32)
        decisive = jnp.maximum(rows[:, buf.span("decisive").start].astype(jnp.int32), 1)
        slot = (first + jax.random.randint(key_step, (batch_size,), 0, decisive)) % buf.capacity
    drawn = buf.replace(rows=buf.rows[slot])
    batch = Transition(drawn.obs, drawn.action, drawn.reward, drawn.next_obs, drawn.terminal)
    weight = ((pool > 0) & (drawn.label != UNLABELLED)).astype(jnp.float32)
    return batch, jnp.maximum(drawn.label, 0.0), weight


@step_scope("sample_batch")
def sample(buf: Buffer, key: jax.Array, batch_size: int) -> tuple[Transition, jax.Array]:
    """A uniform batch of filled slots, and their labels ``[B]``."""
    index = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    drawn = buf.replace(rows=buf.rows[index])
    batch = Transition(drawn.obs, drawn.action, drawn.reward, drawn.next_obs, drawn.terminal)
    return batch, drawn.label
