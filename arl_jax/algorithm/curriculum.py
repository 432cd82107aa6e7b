"""The methods' curriculum rules, and the set of them one program trains.

A rule answers, for one seed at one step, the questions the trainer's step
asks of a method: does the reset phase hand over to the forward phase before
this step; does the forward phase abort before acting; does a finished trial,
or a reset step, end in a manual reset; what reward trains the reset policy;
and where a manual reset puts the robot. Every answer is a pure function of
traced signals, so one compiled step serves every seed.

One program may train several methods side by side (``--sweep method=...``):
each seed's method is an index in its train state, and :class:`Methods` asks
every rule of the program and keeps each seed's own answer (a traced
selection, never a Python branch per seed).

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
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
from flax import struct

from arl_jax.config import Config, ConfigError, lambda_groups, range_name


def band_contains(prob: jax.Array, lambda1: jax.Array, lambda2: jax.Array) -> jax.Array:
    """Where lambda1 <= prob <= lambda2; never where the range is NaN (the `none` range)."""
    prob = jnp.asarray(prob)
    return (prob >= lambda1) & (prob <= lambda2)


RESET, FORWARD = 0, 1  # the phase a seed is in


@struct.dataclass
class Curriculum:
    """A seed's place in the alternation of reset phases and trials, and its method's settings."""

    phase: jax.Array  # () int32, RESET or FORWARD
    phase_steps: jax.Array  # () int32, steps taken in the current phase
    trial: jax.Array  # () int32, id of the current (or next) trial
    trial_start: jax.Array  # () int32, forward-buffer slot of the current trial's first step
    start_prob: jax.Array  # () float32, C(s, a) where the current (or last) trial began
    lambda1: jax.Array  # () float32, per seed so one program can sweep ranges; NaN: no check
    lambda2: jax.Array  # () float32
    method: jax.Array  # () int32, the seed's index into the program's Methods


@struct.dataclass
class Signals:
    """What a rule measures (one seed, one step)."""

    disc_prob: jax.Array  # () C(s, a) at the current state
    reset_steps: jax.Array  # () int32, reset steps taken in this reset phase
    in_initial_region: jax.Array  # () bool, the current state is back where the task starts
    reset_q: jax.Array  # () Q_reset(s, a_forward), for LNT's early abort


@struct.dataclass
class Limits:
    """What a rule compares the signals with (one seed): its range and its method's thresholds."""

    lambda1: jax.Array  # () lowest allowed success probability (NaN: no check)
    lambda2: jax.Array  # () highest allowed success probability (NaN: no check)
    max_reset_steps: jax.Array  # () int32, the longest reset phase
    q_min: jax.Array  # () LNT's abort threshold (NaN for the other methods)


@dataclasses.dataclass(frozen=True)
class Rule:
    """A method's curriculum: ours by default; each baseline overrides what differs."""

    name: str
    description: str
    reads_band: bool = True  # its reset phase reads lambda1 and lambda2 (a lambda sweep changes it)
    has_reset_phase: bool = True
    uses_reset_q: bool = False  # lnt_abort reads Q_reset(s, a) (computed only if so)
    plain_reset_critic: bool = False  # the reset critic learns values without SAC's entropy term

    def reset_phase_limit(self, cfg: Config, reset_steps: int) -> int:
        """The most steps one reset phase may take (``reset_steps`` is T_reset)."""
        return reset_steps

    def abort_threshold(self, cfg: Config, reset_steps: int) -> float:
        """q_min of :meth:`lnt_abort` (NaN where the method never aborts)."""
        return float("nan")

    def hand_over(self, sig: Signals, lim: Limits) -> jax.Array:
        """True where the reset phase ends now and the forward policy acts this step."""
        in_band = band_contains(sig.disc_prob, lim.lambda1, lim.lambda2)
        return in_band | (sig.reset_steps >= lim.max_reset_steps)

    def lnt_abort(self, sig: Signals, lim: Limits) -> jax.Array:
        """True where a running forward phase stops before acting (its trial fails)."""
        return jnp.zeros((), bool)

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        """True where a finished trial is followed by a manual reset."""
        return ~success

    def manual_reset_after_reset_step(
        self, reset_steps: jax.Array, in_initial_region: jax.Array, lim: Limits
    ) -> jax.Array:
        """True where the reset step just taken ends in a manual reset (``reset_steps`` counts it)."""
        return jnp.zeros((), bool)

    def reset_reward(self, novelty: jax.Array, back_in_initial_region: jax.Array) -> jax.Array:
        """The reset policy's reward for a step: RND's novelty of the next state."""
        return novelty

    def manual_reset_state(self, env, key: jax.Array):
        """Where a manual reset puts the robot: the task's initial state distribution."""
        return env.sample_initial_state(key)


@dataclasses.dataclass(frozen=True)
class R3L(Rule):
    reads_band: bool = False

    def hand_over(self, sig: Signals, lim: Limits) -> jax.Array:
        return sig.reset_steps >= lim.max_reset_steps


@dataclasses.dataclass(frozen=True)
class Episodic(Rule):
    reads_band: bool = False
    has_reset_phase: bool = False

    def hand_over(self, sig: Signals, lim: Limits) -> jax.Array:
        return jnp.ones((), bool)

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        return jnp.ones((), bool)


@dataclasses.dataclass(frozen=True)
class OracleEpisodic(Episodic):
    def manual_reset_state(self, env, key: jax.Array):
        """A uniform valid state: the oracle knows every state the task may start from."""
        return env.sample_valid_state(key)


@dataclasses.dataclass(frozen=True)
class LNT(Rule):
    reads_band: bool = False
    uses_reset_q: bool = True
    # q_min is a fraction of the plain return of never getting back (-sum of discount^t): a soft
    # critic's values carry alpha * entropy per step and never fall that low.
    plain_reset_critic: bool = True

    def reset_phase_limit(self, cfg: Config, reset_steps: int) -> int:
        return reset_steps * cfg.lnt.attempts

    def abort_threshold(self, cfg: Config, reset_steps: int) -> float:
        if cfg.lnt.q_min is not None:
            return float(cfg.lnt.q_min)
        never_back = sum(cfg.reset.discount**t for t in range(reset_steps))
        return -(1.0 - cfg.lnt.safety) * never_back

    def hand_over(self, sig: Signals, lim: Limits) -> jax.Array:
        return sig.in_initial_region | (sig.reset_steps >= lim.max_reset_steps)

    def lnt_abort(self, sig: Signals, lim: Limits) -> jax.Array:
        return sig.reset_q < lim.q_min

    def manual_reset_after_trial(self, success: jax.Array) -> jax.Array:
        return jnp.zeros((), bool)

    def manual_reset_after_reset_step(self, reset_steps, in_initial_region, lim):
        return (reset_steps >= lim.max_reset_steps) & ~in_initial_region

    def reset_reward(self, novelty: jax.Array, back_in_initial_region: jax.Array) -> jax.Array:
        """0 back in the initial region, -1 elsewhere (LNT's reset task)."""
        return back_in_initial_region.astype(jnp.float32) - 1.0


RULES: dict[str, Rule] = {
    "ours": Rule("ours", "success-discriminator curriculum (Lee & Seo, Algorithm 1)"),
    "r3l": R3L("r3l", "RND reset policy for a fixed T_reset steps (Zhu et al. 2020)"),
    "reset_rl": Episodic("reset_rl", "episodic SAC, manual reset to the initial state after every episode"),
    "oracle_rl": OracleEpisodic(
        "oracle_rl", "episodic SAC, manual reset to a uniform valid state after every episode"
    ),
    "lnt": LNT(
        "lnt", "Leave No Trace: early abort on the reset Q, reset to the initial region (Eysenbach et al.)"
    ),
}


def get_rule(name: str) -> Rule:
    if name not in RULES:
        raise ConfigError(f"unknown method {name!r}; valid methods: {', '.join(sorted(RULES))}")
    return RULES[name]


@dataclasses.dataclass(frozen=True)
class Group:
    """Seeds of one program that share a method and a success-probability range."""

    method: str
    lambda1: float | None
    lambda2: float | None

    @property
    def range(self) -> str:
        return range_name(self.lambda1, self.lambda2)


def group_labels(groups: Sequence[Group]) -> list[str]:
    """Short names of a program's groups: the method where the methods differ, the range where a
    method's ranges do, both where both do."""
    several_methods = len({g.method for g in groups}) > 1

    def label(g: Group) -> str:
        several_ranges = sum(h.method == g.method for h in groups) > 1
        parts = ([g.method] if several_methods else []) + ([g.range] if several_ranges else [])
        return " ".join(parts) or g.method

    return [label(g) for g in groups]


def program_groups(cfg: Config) -> list[Group]:
    """The groups one program trains, ``cfg.seeds`` seeds each: every method of the method sweep
    (or ``cfg.method``), the ones that read lambda1 and lambda2 once per range of the lambda sweep."""
    names = cfg.sweep_method or (cfg.method,)
    if len(set(names)) != len(names):
        raise ConfigError(f"--sweep method names a method twice: {','.join(names)}")
    rules = [get_rule(name) for name in names]
    c = cfg.curriculum
    swept = bool(c.sweep_lambda1 or c.sweep_lambda2)
    if swept and not any(rule.reads_band for rule in rules):
        raise ConfigError(
            f"a lambda sweep changes only methods whose reset phase reads C's range (ours); "
            f"{', '.join(names)} would train the same seeds several times"
        )
    groups = []
    for rule in rules:
        ranges = lambda_groups(c) if rule.reads_band else [(c.lambda1, c.lambda2)]
        groups += [Group(rule.name, lambda1, lambda2) for lambda1, lambda2 in ranges]
    return groups


@dataclasses.dataclass(frozen=True)
class Methods:
    """The rules of one program. Each question is put to every rule, and each seed keeps the
    answer of its own (``method``: the seed's index into ``rules``); with one rule, its answer."""

    rules: tuple[Rule, ...]

    @classmethod
    def of(cls, groups: Sequence[Group]) -> Methods:
        names = list(dict.fromkeys(g.method for g in groups))
        return cls(tuple(get_rule(name) for name in names))

    def index(self, name: str) -> int:
        return [rule.name for rule in self.rules].index(name)

    @property
    def uses_reset_q(self) -> bool:
        return any(rule.uses_reset_q for rule in self.rules)

    def mixes(self, answer: Callable[[Rule], object]) -> bool:
        """Whether the rules' static ``answer`` differs between them."""
        return len({answer(rule) for rule in self.rules}) > 1

    def pick(self, method: jax.Array, answer: Callable[[Rule], object]):
        """Each seed's rule's ``answer`` (a pytree of arrays or Python numbers)."""
        answers = [answer(rule) for rule in self.rules]
        if len(answers) == 1:
            return answers[0]
        return jax.tree.map(lambda *xs: jax.lax.select_n(method, *map(jnp.asarray, xs)), *answers)

    def limits(self, cur: Curriculum, cfg: Config, reset_steps: int) -> Limits:
        """The seed's range and its method's thresholds (``reset_steps`` is T_reset)."""
        return Limits(
            lambda1=cur.lambda1,
            lambda2=cur.lambda2,
            max_reset_steps=self.pick(cur.method, lambda r: jnp.int32(r.reset_phase_limit(cfg, reset_steps))),
            q_min=self.pick(cur.method, lambda r: jnp.float32(r.abort_threshold(cfg, reset_steps))),
        )
