"""The methods' curriculum rules, chosen in Python by name (never by a traced index).

A rule answers, for one seed at one step, the questions the trainer's step
asks of a method: does the reset phase hand over to the forward phase before
this step, and does a finished trial need a manual reset. Every answer is a
pure function of traced signals, so one compiled step serves every seed.
"""

from __future__ import annotations

import abc
import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


def band_contains(prob: jax.Array, lambda1: jax.Array, lambda2: jax.Array) -> jax.Array:
    """Where lambda1 <= prob <= lambda2."""
    prob = jnp.asarray(prob)
    return (prob >= lambda1) & (prob <= lambda2)


@struct.dataclass
class Signals:
    """What a rule may look at (one seed, one step)."""

    disc_prob: jax.Array  # () C(s, a) with a ~ pi_r(.|s), at the current state
    lambda1: jax.Array  # () lowest allowed success probability
    lambda2: jax.Array  # () highest allowed success probability
    reset_steps: jax.Array  # () int32, reset steps already taken in this reset phase
    max_reset_steps: int = struct.field(pytree_node=False)  # T_reset


@dataclasses.dataclass(frozen=True)
class Rule(abc.ABC):
    """A method's curriculum. Subclasses override the decisions."""

    name: str
    description: str

    @abc.abstractmethod
    def hand_over(self, sig: Signals) -> jax.Array:
        """True where the reset phase ends now and the forward policy acts this step."""

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        """True where a finished trial is followed by a manual reset (counted in MR)."""
        return ~success


@dataclasses.dataclass(frozen=True)
class Ours(Rule):
    """Lee & Seo: reset until lambda1 <= C(s, a) <= lambda2 (or T_reset steps), manual reset on failure."""

    def hand_over(self, sig: Signals) -> jax.Array:
        in_band = band_contains(sig.disc_prob, sig.lambda1, sig.lambda2)
        return in_band | (sig.reset_steps >= sig.max_reset_steps)


RULES: dict[str, Rule] = {
    "ours": Ours("ours", "success-discriminator curriculum (Lee & Seo, Algorithm 1)"),
}


def get_rule(name: str) -> Rule:
    if name not in RULES:
        raise ValueError(f"unknown method {name!r}; valid methods: {', '.join(sorted(RULES))}")
    return RULES[name]
