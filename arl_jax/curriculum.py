"""The methods' curriculum rules, chosen in Python by name (never by a traced index).

A rule answers, for one seed at one step, the questions the trainer's step
asks of a method: does the reset phase hand over to the forward phase before
this step; does the forward phase abort before acting; does a finished trial,
or a reset step, end in a manual reset; what reward trains the reset policy;
and where a manual reset puts the robot. Every answer is a pure function of
traced signals, so one compiled step serves every seed.

| method | reset phase ends | manual reset (counted in MR) | reset reward |
| --- | --- | --- | --- |
| ours | lambda1 <= C(s, a) <= lambda2, or T_reset steps | after a failed trial | RND |
| r3l | after T_reset steps | after a failed trial | RND |
| reset_rl | at once (no reset phase) | after every trial, to the initial state | - |
| oracle_rl | at once (no reset phase) | after every trial, to a uniform valid state | - |
| lnt | back in the initial region, or attempts x T_reset steps | if not back by then | in region - 1 |

A trial (the forward phase) is the same for every method: T_forward steps, or fewer where LNT
aborts it (curriculum.trial_end=first_success also ends it at the first step in the goal).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


def band_contains(prob: jax.Array, lambda1: jax.Array, lambda2: jax.Array) -> jax.Array:
    """Where lambda1 <= prob <= lambda2; never where the range is NaN (the `none` range)."""
    prob = jnp.asarray(prob)
    return (prob >= lambda1) & (prob <= lambda2)


@struct.dataclass
class Signals:
    """What a rule may look at (one seed, one step)."""

    disc_prob: jax.Array  # () C(s, a) at the current state
    lambda1: jax.Array  # () lowest allowed success probability (NaN: no check)
    lambda2: jax.Array  # () highest allowed success probability (NaN: no check)
    reset_steps: jax.Array  # () int32, reset steps taken in this reset phase
    in_initial_region: jax.Array  # () bool, the current state is back where the task starts
    reset_q: jax.Array  # () Q_reset(s, a_forward), for LNT's early abort
    q_min: jax.Array  # () LNT's abort threshold
    max_reset_steps: int = struct.field(pytree_node=False)  # the longest reset phase


@dataclasses.dataclass(frozen=True)
class Rule:
    """A method's curriculum: ours by default; each baseline overrides what differs."""

    name: str
    description: str
    reset_reward: str = "rnd"  # "rnd" or "initial_region"
    manual_reset_to: str = "initial"  # "initial" or "valid"
    has_reset_phase: bool = True
    uses_reset_q: bool = False  # abort_forward reads Q_reset(s, a) (computed only if so)
    plain_reset_critic: bool = False  # the reset critic learns values without SAC's entropy term

    def reset_phase_limit(self, reset_steps: int, lnt_attempts: int) -> int:
        """The most steps one reset phase may take."""
        return reset_steps

    def hand_over(self, sig: Signals) -> jax.Array:
        """True where the reset phase ends now and the forward policy acts this step."""
        in_band = band_contains(sig.disc_prob, sig.lambda1, sig.lambda2)
        return in_band | (sig.reset_steps >= sig.max_reset_steps)

    def abort_forward(self, sig: Signals) -> jax.Array:
        """True where a running forward phase stops before acting (its trial fails)."""
        return jnp.zeros((), bool)

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        """True where a finished trial is followed by a manual reset."""
        return ~success

    def manual_reset_after_reset_step(
        self, reset_steps: jax.Array, in_initial_region: jax.Array, max_reset_steps: int
    ) -> jax.Array:
        """True where the reset step just taken ends in a manual reset (``reset_steps`` counts it)."""
        return jnp.zeros((), bool)


@dataclasses.dataclass(frozen=True)
class R3L(Rule):
    def hand_over(self, sig: Signals) -> jax.Array:
        return sig.reset_steps >= sig.max_reset_steps


@dataclasses.dataclass(frozen=True)
class Episodic(Rule):
    has_reset_phase: bool = False

    def hand_over(self, sig: Signals) -> jax.Array:
        return jnp.ones((), bool)

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        return jnp.ones((), bool)


@dataclasses.dataclass(frozen=True)
class LNT(Rule):
    reset_reward: str = "initial_region"
    uses_reset_q: bool = True
    # q_min is a fraction of the plain return of never getting back (-sum of discount^t): a soft
    # critic's values carry alpha * entropy per step and never fall that low.
    plain_reset_critic: bool = True

    def reset_phase_limit(self, reset_steps: int, lnt_attempts: int) -> int:
        return reset_steps * lnt_attempts

    def hand_over(self, sig: Signals) -> jax.Array:
        return sig.in_initial_region | (sig.reset_steps >= sig.max_reset_steps)

    def abort_forward(self, sig: Signals) -> jax.Array:
        return sig.reset_q < sig.q_min

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        return jnp.zeros((), bool)

    def manual_reset_after_reset_step(self, reset_steps, in_initial_region, max_reset_steps):
        return (reset_steps >= max_reset_steps) & ~in_initial_region


RULES: dict[str, Rule] = {
    "ours": Rule("ours", "success-discriminator curriculum (Lee & Seo, Algorithm 1)"),
    "r3l": R3L("r3l", "RND reset policy for a fixed T_reset steps (Zhu et al. 2020)"),
    "reset_rl": Episodic("reset_rl", "episodic SAC, manual reset to the initial state after every episode"),
    "oracle_rl": Episodic(
        "oracle_rl",
        "episodic SAC, manual reset to a uniform valid state after every episode",
        manual_reset_to="valid",
    ),
    "lnt": LNT(
        "lnt", "Leave No Trace: early abort on the reset Q, reset to the initial region (Eysenbach et al.)"
    ),
}


def get_rule(name: str) -> Rule:
    if name not in RULES:
        raise ValueError(f"unknown method {name!r}; valid methods: {', '.join(sorted(RULES))}")
    return RULES[name]
