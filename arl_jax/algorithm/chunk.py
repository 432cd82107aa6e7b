"""The chunk runner: ``speed.chunk_steps`` of :meth:`step.Algorithm.step` in one ``lax.scan``, with the
two roles' SAC states carried in :class:`RoleSlots` where both roles' learners have the same shapes,
and the jitted program over every seed (sharded along the seed mesh, its state donated). It wraps
the step without changing it: the step reads and updates the roles through the layout it is given.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from arl_jax.algorithm import sharding
from arl_jax.algorithm.curriculum import FORWARD
from arl_jax.algorithm.step import Algorithm, Roles, TrainState
from arl_jax.config import Config
from arl_jax.learners.sac import SAC, SACState
from arl_jax.trees import select_tree


@struct.dataclass
class RoleSlots:
    """Both roles' SAC states held as the acting role's and the idle role's, through a chunk: the
    step updates ``acting`` where it lies, and the two trade places only on the steps where the
    role changes (:class:`step.Roles`'s interface; why this layout: benchmarks/RESULTS.md)."""

    acting: SACState
    idle: SACState
    acting_is_forward: jax.Array  # () bool

    @classmethod
    def of(cls, forward: SACState, reset: SACState, acting_is_forward: jax.Array) -> RoleSlots:
        return cls(
            select_tree(acting_is_forward, forward, reset),
            select_tree(acting_is_forward, reset, forward),
            acting_is_forward,
        )

    @property
    def forward(self) -> SACState:
        return select_tree(self.acting_is_forward, self.acting, self.idle)

    @property
    def reset(self) -> SACState:
        return select_tree(self.acting_is_forward, self.idle, self.acting)

    def acting_as(self, forward_now: jax.Array) -> RoleSlots:
        """The slots with ``forward_now``'s role acting. A loop run once or not at all, not a select
        or ``lax.cond``: under vmap it runs only on the steps where some seed's role changed, and a
        loop's carry stays in place (a cond's pass-through branch copies every leaf)."""

        def swap(carry):
            slots, _ = carry
            return slots.replace(
                acting=slots.idle, idle=slots.acting, acting_is_forward=~slots.acting_is_forward
            ), False

        pending = forward_now != self.acting_is_forward
        return jax.lax.while_loop(lambda carry: carry[1], swap, (self, pending))[0]

    def update(
        self, forward_now, keep_forward, keep_reset, forward_sac: SAC, reset_sac: SAC, forward_in, reset_in
    ) -> tuple[RoleSlots, dict, dict]:
        """:meth:`step.Roles.update` computing one update, the acting slot's: the roles' learners have
        the same shapes, so the forward role's SAC (its methods take the state and hyperparameters
        as arguments) updates either, with that role's batch, key and hyperparameters."""
        slots = self.acting_as(forward_now)
        new, metrics = forward_sac.update(slots.acting, *select_tree(forward_now, forward_in, reset_in))
        return (
            slots.replace(acting=select_tree(keep_forward | keep_reset, new, slots.acting)),
            metrics,
            metrics,
        )


def uses_role_slots(cfg: Config) -> bool:
    """Whether a chunk carries the roles in :class:`RoleSlots`: where both roles' learners have the
    same shapes and Adam settings one update (of the role that acted) serves both; otherwise the
    chunk carries :class:`step.Roles` and both are updated."""
    return (cfg.forward.hidden_sizes, cfg.forward.adam_b1, cfg.forward.adam_b2) == (
        cfg.reset.hidden_sizes,
        cfg.reset.adam_b1,
        cfg.reset.adam_b2,
    )


Carry = tuple[TrainState, object]  # the state without its two SAC states, and their layout


def carry_of(state: TrainState, slots: bool) -> Carry:
    """What a chunk's loop carries: the state without its two SAC states, and those in
    :class:`RoleSlots` (``slots``) or in :class:`step.Roles`."""
    if slots:
        roles = RoleSlots.of(state.forward, state.reset, state.curriculum.phase == FORWARD)
    else:
        roles = Roles(state.forward, state.reset)
    return state.replace(forward=None, reset=None), roles


def state_of(carry: Carry) -> TrainState:
    """The state a chunk's loop carry holds (the inverse of :func:`carry_of`)."""
    state, roles = carry
    return state.replace(forward=roles.forward, reset=roles.reset)


def step(algorithm: Algorithm, carry: Carry) -> tuple[Carry, dict]:
    """:meth:`step.Algorithm.step` on a chunk's loop carry."""
    state, roles, metrics = algorithm.step_roles(*carry)
    return (state, roles), metrics


def chunk(algorithm: Algorithm, state: TrainState) -> tuple[TrainState, dict]:
    """``cfg.speed.chunk_steps`` steps of one seed; metrics (float32) stacked ``[chunk_steps]``."""
    cfg = algorithm.cfg
    names: list[str] = []

    def body(carry, _):
        carry, metrics = step(algorithm, carry)
        names[:] = metrics
        # One row per step: the scan writes each output with its own kernel, one per metric.
        return carry, jnp.stack([metrics[k].astype(jnp.float32) for k in names])

    carry, rows = jax.lax.scan(
        body,
        carry_of(state, uses_role_slots(cfg)),
        None,
        length=cfg.speed.chunk_steps,
        unroll=cfg.speed.scan_unroll,
    )
    return state_of(carry), {k: rows[:, i] for i, k in enumerate(names)}


def one_step(algorithm: Algorithm, state: TrainState) -> tuple[TrainState, dict]:
    """A chunk of one step, laid out as a chunk's loop runs it (the CPU's step estimate costs it)."""
    carry, metrics = step(algorithm, carry_of(state, uses_role_slots(algorithm.cfg)))
    return state_of(carry), metrics


def program(algorithm: Algorithm, reduce, mesh: jax.sharding.Mesh | None = None):
    """The jitted chunk over every seed (vmapped; with ``mesh``, each device runs its own seeds),
    its state donated: state -> (state, ``reduce`` of the chunk's metrics)."""

    def run(state):
        state, metrics = jax.vmap(lambda s: chunk(algorithm, s))(state)
        return state, reduce(metrics)

    return jax.jit(run if mesh is None else sharding.per_device(run, mesh), donate_argnums=0)
