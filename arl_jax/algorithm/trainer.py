"""The program of a run: ``cfg.seeds`` seeds of each method and range side by side, their initial
states, sizes and keys, and the scanned chunk (``algorithm/chunk.py``) of Algorithm 1's step
(``algorithm/step.py``), vmapped over the seeds."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm import chunk as chunk_lib
from arl_jax.algorithm.curriculum import FORWARD, RESET, Group
from arl_jax.algorithm.sharding import seed_sharding
from arl_jax.algorithm.step import Algorithm, Counters, TrainState, nan_if_none
from arl_jax.config import Config, buffer_capacity, with_buffer_capacity

__all__ = ["FORWARD", "RESET", "Counters", "TrainState", "Trainer"]


class Trainer(Algorithm):
    """The static parts of a run's program (its seeds, groups and sizes) over :class:`Algorithm`'s."""

    @property
    def n_seeds(self) -> int:
        """Seeds in the program: ``cfg.seeds`` for each group (method and range)."""
        return self.cfg.seeds * len(self.groups)

    def buffer_bytes(self) -> int:
        """Host or device bytes the buffers of all seeds need."""
        per = buffer_lib.nbytes(self.derived.buffer_capacity, self.env.observation_size, self.env.action_size)
        return 2 * self.n_seeds * per

    def batch_bytes(self) -> int:
        """An estimate of the bytes one step's updates hold in batch-sized temporaries, all seeds:
        each network's layer outputs, their gradients and pre-activations (float32) for every
        sample of the batch. The forward and reset learners pass an actor and two critics and
        their targets (four passes), RND its target and predictor, C one."""
        obs, act = self.env.observation_size, self.env.action_size
        cfg = self.cfg
        units = sum(
            passes * (sum(getattr(cfg, section).hidden_sizes) + obs + act)
            for section, passes in (("forward", 4), ("reset", 4), ("rnd", 2), ("disc", 1))
        )
        return self.n_seeds * cfg.batch_size * 4 * 3 * units

    def state_bytes(self) -> int:
        """Bytes the whole train state of all seeds needs (buffers, networks, targets, optimiser
        states), from its shapes alone: nothing is allocated."""
        shapes = jax.eval_shape(self.init, jax.random.PRNGKey(0))
        return self.n_seeds * sum(x.size * x.dtype.itemsize for x in jax.tree.leaves(shapes))

    def seed_keys(self) -> jax.Array:
        """``[n_seeds, 2]``: seed i's key depends on the base seed and i only (not on the seed
        count or ``first_seed``), and seed i of every group gets the same key, so groups are
        compared paired."""
        base = jax.random.PRNGKey(self.cfg.seed)
        return jax.vmap(lambda i: jax.random.fold_in(base, i))(jnp.asarray(self.seed_indices()))

    def seed_indices(self) -> list[int]:
        """``[n_seeds]``: each seed's index i in its group (from ``cfg.first_seed``), which its keys
        and its rows in the metrics carry."""
        first = self.cfg.first_seed
        return [first + i for _ in self.groups for i in range(self.cfg.seeds)]

    def seed_groups(self) -> list[Group]:
        """``[n_seeds]``: the group of each seed in the program (``cfg.seeds`` in a row per group)."""
        return [g for g in self.groups for _ in range(self.cfg.seeds)]

    def seed_lambdas(self) -> tuple[jax.Array, jax.Array]:
        """``[n_seeds]`` lambda1 and lambda2 of each seed in the program (NaN: no check)."""
        lambda1 = [nan_if_none(g.lambda1) for g in self.seed_groups()]
        lambda2 = [nan_if_none(g.lambda2) for g in self.seed_groups()]
        return jnp.asarray(lambda1, jnp.float32), jnp.asarray(lambda2, jnp.float32)

    def seed_methods(self) -> jax.Array:
        """``[n_seeds]`` int32: each seed's index into ``methods``."""
        return jnp.asarray([self.methods.index(g.method) for g in self.seed_groups()], jnp.int32)

    def init_all(self, mesh: jax.sharding.Mesh | None = None) -> TrainState:
        """Seed-stacked TrainState of the whole program; with ``mesh``, built sharded along its
        seed axis (each device allocates only its own seeds' buffers)."""
        init = _init_program(self, mesh)
        return init(self.seed_keys(), *self.seed_lambdas(), self.seed_methods())

    def chunk(self, state: TrainState) -> tuple[TrainState, dict]:
        """``cfg.speed.chunk_steps`` steps of one seed (:func:`chunk.chunk`)."""
        return chunk_lib.chunk(self, state)


def trainer_for(cfg: Config) -> Trainer:
    """The Trainer of ``cfg``, one per config in a process: the programs jitted over it are traced
    once, so a second run, resume or evaluation of one config in a process (a notebook, a script of
    runs, the tests) starts in seconds instead of tracing the physics and the learners again. Its
    ``cfg`` names the buffer capacity the buffers allocate (at most ``steps``), as a resumed run's
    pinned config does, so a run and its resume share one."""
    return _trainer_for(with_buffer_capacity(cfg, buffer_capacity(cfg)))


@functools.lru_cache(maxsize=4)
def _trainer_for(cfg: Config) -> Trainer:
    return Trainer(cfg)


@functools.lru_cache(maxsize=8)
def _init_program(trainer: Trainer, mesh: jax.sharding.Mesh | None):
    out_shardings = None if mesh is None else seed_sharding(mesh)
    return jax.jit(jax.vmap(trainer.init), out_shardings=out_shardings)
