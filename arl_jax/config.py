"""Frozen config dataclasses with the paper's defaults (Table I), loading and overrides.

A config is built from the defaults below, then a TOML file (``--config``),
then ``--set section.field=value`` overrides, in that order. Unknown keys are
errors that name the valid ones. Values that follow from others (the reset and
forward phase lengths when left unset, the allocated buffer size) are derived
by :func:`derived`, never written back.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
import types
import typing
from pathlib import Path
from typing import Any

from envs.base import PhysicsOptions

CONFIG_DIR = Path(__file__).resolve().parent.parent / "configs"
COMPUTE_DTYPES = ("auto", "float32", "bfloat16")
MOMENT_DTYPES = ("float32", "bfloat16")
DISC_INPUTS = ("state_action", "state")
TRIAL_ENDS = ("horizon", "first_success")
REWARD_SCALES = ("recent", "all_time", "raw")
DISC_BALANCES = ("transition", "trial")


@dataclasses.dataclass(frozen=True)
class SACConfig:
    """One soft actor-critic learner (forward or reset policy)."""

    hidden_sizes: tuple[int, ...] = (512, 512)
    """Hidden layer widths of actor and critics (ReLU)."""
    learning_rate: float = 1e-4
    """Adam learning rate of actor and critics."""
    adam_b1: float = 0.9
    """Adam beta1."""
    adam_b2: float = 0.999
    """Adam beta2."""
    discount: float = 0.99
    """Discount factor gamma."""
    tau: float = 0.005
    """Target smoothing coefficient (the target is updated every gradient step)."""
    alpha: float = 0.4
    """Entropy temperature (fixed, as in the paper's Table I)."""
    scale_alpha_by_action_size: bool = False
    """Use alpha x 2 / action size: the entropy bonus weighs per action dimension what it does on
    the 2-D mazes (0.4 x 2/9 = 0.089 on the claw, 0.1 on the ant), where a 9-D action's largest
    entropy bonus at 0.4 (2.5 a step) outweighs the sparse reward (results/h100_2026-12-24_ant_claw/).
    On for the forward policy (results/h200_2026-12-24_pose_ant_scaled_alpha/); no change on the
    mazes. False: Table I's alpha for every task (the paper's)."""
    entropy_backup: bool | None = None
    """Put SAC's entropy bonus in the critic's target. Unset: standard SAC (on), except where the
    method or the trial's end needs a plain critic: LNT's reset critic (its abort threshold is a
    plain value) and the forward critic under curriculum.trial_end=first_success."""
    clip_target: bool = False
    """Clip the critic's TD target to the most the task can pay, (1 + alpha * action_size * log 2)
    / (1 - discount): a reward of at most 1 a step plus the largest entropy of a tanh-squashed
    policy. A guard against overestimation where the data no longer reach; off in the paper.
    Forward critic only (the reset reward has no bound)."""


@dataclasses.dataclass(frozen=True)
class RNDConfig:
    """Random network distillation: the reset policy's novelty reward."""

    hidden_sizes: tuple[int, ...] = (512, 512)
    """Hidden layer widths of the target and predictor networks."""
    embedding_size: int = 128
    """Output size k of f(s) and f_hat(s)."""
    learning_rate: float = 1e-4
    """Adam learning rate of the predictor."""
    reward_scale: str = "recent"
    """The reset reward is the prediction error divided by the standard deviation of the errors of
    the last std_window reset steps (recent), of every reset step so far (all_time), or the error
    as it is (raw: the paper's formula). Why recent: docs/paper.md."""
    std_window: int = 1_000
    """Reset steps the recent standard deviation averages over (an exponential window)."""


@dataclasses.dataclass(frozen=True)
class DiscriminatorConfig:
    """The success discriminator C(s, a), trained with RMSprop on relabeled transitions."""

    hidden_sizes: tuple[int, ...] = (512, 512)
    """Hidden layer widths."""
    learning_rate: float = 1e-4
    """RMSprop learning rate."""
    window: int = 50_000
    """Train on the newest ``window`` labelled forward transitions only (50,000: the last 100
    trials of 500 steps), so old labels age out and C follows the forward policy as it improves;
    0: on all of the forward buffer (the paper's). Why the default differs: README, where we differ."""
    inputs: str = "state_action"
    """What C reads: state_action, C(s, a) as the paper defines it (the band checked at the action
    ``curriculum.score_with_forward_action`` names), or state, C(s): the action is left out (zeros)
    in training and in every check. Not yet measured at the paper's settings."""
    balance: str = "transition"
    """How C's batch weighs its data: transition (each labelled transition alike: the paper's) or
    trial (each trial alike, spread over its steps up to and including its first step into the
    goal: the steps a successful trial then sits in the goal no longer outnumber the rest)."""


@dataclasses.dataclass(frozen=True)
class CurriculumConfig:
    """When the reset phase hands over to the forward phase."""

    lambda1: float | None = 0.3
    """Lowest success probability C(s, a) at which a reset phase may end; none (with lambda2 none):
    no discriminator check, the reset phase always runs T_reset steps (random initial states)."""
    lambda2: float | None = 0.7
    """Highest success probability C(s, a) at which a reset phase may end; none: see lambda1."""
    sweep_lambda1: tuple[float | None, ...] = ()
    """Several lambda1 values trained side by side (paired with sweep_lambda2); seeds per value."""
    sweep_lambda2: tuple[float | None, ...] = ()
    """Several lambda2 values, paired with sweep_lambda1 (same length, or one of them empty)."""
    score_with_forward_action: bool = False
    """Score C(s, a) with a ~ pi_f(.|s) instead of the reset policy's action (the paper's choice)."""
    reset_steps: int | None = None
    """T_reset, the longest reset phase; unset means the env's episode horizon."""
    forward_steps: int | None = None
    """T_forward, the length of a forward phase (a trial); unset means the env's episode horizon."""
    trial_end: str = "horizon"
    """How a trial ends. horizon (Algorithm 1): after exactly T_forward steps; the task reward
    1(s' in G) is paid on every step, no transition is terminal, and the outcome is whether the
    last state is in the goal. first_success (an earlier reading, kept for comparison): at the
    first step in the goal, terminal there, and no entropy term in the forward critic's target."""


@dataclasses.dataclass(frozen=True)
class LNTConfig:
    """Leave No Trace's early abort and reset attempts."""

    safety: float = 0.3
    """Abort when Q_reset(s, a) < q_min = -(1 - safety) * sum_{t < T_reset} discount^t."""
    q_min: float | None = None
    """An explicit abort threshold instead of the one computed from safety."""
    attempts: int = 1
    """Reset attempts of T_reset steps each before a manual reset."""


@dataclasses.dataclass(frozen=True)
class CheckpointConfig:
    """Orbax checkpoints of the whole train state in RUN_DIR/checkpoints."""

    every: int = 100_000
    """Env steps between checkpoints, taken at the first log step (eval_every) at least this far from
    the last; one is also saved at the end and on Ctrl-C or SIGTERM."""
    every_minutes: float = 10.0
    """Also save at the end of the first chunk this many minutes of wall time after the last save
    (between log steps too), so that a kill loses minutes whatever a step costs; 0: steps only."""
    keep: int = 3
    """Checkpoints kept (the newest)."""
    buffers: bool = True
    """Save the replay buffers too (needed for an exact resume; large at the paper's capacity)."""


@dataclasses.dataclass(frozen=True)
class BufferConfig:
    """Replay buffers (one forward and one reset buffer per seed)."""

    capacity: int = 5_000_000
    """Transitions per buffer; only min(capacity, steps) is allocated, since no more can be written."""


@dataclasses.dataclass(frozen=True)
class SpeedConfig:
    """How the step is run, never what it computes: each option gives the same algorithm (floats may
    differ in the last bits where XLA fuses differently). Measured effects: benchmarks/RESULTS.md.
    Their keys were top-level before 2026-12-22 (``chunk_steps``...), and those still load."""

    chunk_steps: int = 1_000
    """Env steps per compiled lax.scan call; must divide eval_every."""
    scan_unroll: int = 1
    """Steps per iteration of the chunk's loop (``lax.scan``'s ``unroll``): a speed option, same
    algorithm (floats differ in the last bits: XLA fuses across steps), a longer compile. Its
    measured effect: benchmarks/RESULTS.md."""
    chunk_auto: bool = True
    """On a CPU, shorten chunk_steps where a chunk would take over ~6 s (estimated from the step's
    FLOPs before compiling), so that progress shows and a stop comes within seconds."""
    compute_dtype: str = "auto"
    """Dtype of every network's matmuls and activations: float32, bfloat16 (parameters, Adam
    moments, targets and losses stay float32), or auto: bfloat16 on a GPU, float32 elsewhere
    (a run records the one it used). Its effect on learning and speed: benchmarks/RESULTS.md."""
    moment_dtype: str = "float32"
    """Storage dtype of Adam's first moment (the SAC learners' and RND's): float32, or bfloat16
    (half its bytes read and written a step; changes the floats, so a default only with learning
    evidence). Its measured effect: benchmarks/RESULTS.md."""
    devices: int | None = None
    """Devices to spread the seeds over (a `seed` mesh axis); unset: as many of the visible devices
    as divide the seed count evenly."""


@dataclasses.dataclass(frozen=True)
class Config:
    """Everything a training run needs. Defaults are the paper's Table I."""

    env: str = "maze2d_1way"
    """Environment name (see envs.names())."""
    method: str = "ours"
    """Curriculum method."""
    sweep_method: tuple[str, ...] = ()
    """Several methods trained side by side in one program (``--sweep method=ours,r3l``), ``seeds``
    seeds each; a lambda sweep then applies to the methods that read lambda1 and lambda2 (ours).
    Empty: ``method`` alone."""
    seeds: int = 10
    """Seeds trained in parallel (vmapped)."""
    seed: int = 0
    """Base random seed; seed i of a run uses fold_in(PRNGKey(seed), i)."""
    first_seed: int = 0
    """Index i of the run's first seed: it trains seeds first_seed .. first_seed + seeds - 1, so the
    seeds of one experiment can be split over programs or machines (``--seeds 1 --set
    first_seed=3`` is seed 3 of a 10-seed run, with its keys)."""
    steps: int = 1_000_000
    """Env steps per seed."""
    batch_size: int = 256
    """Batch size of every update."""
    warmup_steps: int = 5_000
    """Initial env steps with uniform random actions and no updates (fills the buffers)."""
    eval_every: int = 10_000
    """Env steps between evaluations (and metric rows)."""
    eval_episodes: int = 100
    """Episodes from uniform valid initial states per evaluation and seed."""
    forward: SACConfig = SACConfig(learning_rate=1e-4, scale_alpha_by_action_size=True)
    """Forward policy (sparse task reward)."""
    reset: SACConfig = SACConfig(learning_rate=3e-5)
    """Reset policy (RND novelty reward)."""
    rnd: RNDConfig = RNDConfig()
    """Novelty model of the reset policy."""
    disc: DiscriminatorConfig = DiscriminatorConfig()
    """Success discriminator."""
    curriculum: CurriculumConfig = CurriculumConfig()
    """Phase switching."""
    buffer: BufferConfig = BufferConfig()
    """Replay buffers."""
    lnt: LNTConfig = LNTConfig()
    """Settings of the lnt method."""
    checkpoint: CheckpointConfig = CheckpointConfig()
    """Checkpointing."""
    speed: SpeedConfig = SpeedConfig()
    """How the step runs (chunks, unrolling, dtype, devices): speed, not the algorithm."""
    physics: PhysicsOptions = PhysicsOptions()
    """How the env is simulated (implementation, substeps, solver, contacts; ``envs.PhysicsOptions``,
    each env's settings and why in docs/environments.md); unset fields keep the env's own."""


def _field_types(cls) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _is_dataclass_type(tp) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def valid_keys(cls=Config, prefix: str = "") -> list[str]:
    """Every settable dotted key, e.g. ``curriculum.lambda1``."""
    keys = []
    for name, tp in _field_types(cls).items():
        if _is_dataclass_type(tp):
            keys.extend(valid_keys(tp, f"{prefix}{name}."))
        else:
            keys.append(f"{prefix}{name}")
    return keys


class ConfigError(ValueError):
    """A bad config key or value."""


def _coerce(value: Any, tp, key: str) -> Any:
    """Convert a TOML value or a --set string to the field's type."""
    origin = typing.get_origin(tp)
    if origin in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if value is None or (isinstance(value, str) and value.lower() in ("none", "null", "")):
            return None
        return _coerce(value, args[0], key)
    if origin is tuple:
        (inner, _) = typing.get_args(tp)
        if isinstance(value, str):
            value = [v.strip() for v in value.replace("(", "").replace(")", "").split(",") if v.strip()]
        return tuple(_coerce(v, inner, key) for v in value)
    try:
        if tp is bool:
            if isinstance(value, str):
                if value.lower() in ("true", "1", "yes"):
                    return True
                if value.lower() in ("false", "0", "no"):
                    return False
                raise ValueError(value)
            return bool(value)
        if tp is int:
            if isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            return int(float(value)) if isinstance(value, str) else int(value)
        if tp is float:
            return float(value)
        if tp is str:
            return str(value)
    except (TypeError, ValueError):
        raise ConfigError(f"{key}: cannot read {value!r} as {tp.__name__}") from None
    raise ConfigError(f"{key}: unsupported field type {tp}")


# Keys that moved into a section, by their old top-level name: a run's config.json, a TOML file or
# a --set that uses the old name still loads.
MOVED_KEYS = {
    name: f"speed.{name}" for name in ("chunk_steps", "chunk_auto", "scan_unroll", "compute_dtype", "devices")
}


def _moved(updates: dict[str, Any]) -> dict[str, Any]:
    """``updates`` with the top-level keys of MOVED_KEYS put under their sections."""
    out = {k: v for k, v in updates.items() if k not in MOVED_KEYS}
    for old in updates.keys() & MOVED_KEYS.keys():
        section, name = MOVED_KEYS[old].split(".")
        out[section] = {**out.get(section, {}), name: updates[old]}
    return out


def _apply(cfg, updates: dict[str, Any], prefix: str = ""):
    if not prefix:
        updates = _moved(updates)
    types_ = _field_types(type(cfg))
    changes = {}
    for name, value in updates.items():
        key = f"{prefix}{name}"
        if name not in types_:
            raise ConfigError(f"unknown config key {key!r}; valid keys: {', '.join(valid_keys())}")
        tp = types_[name]
        if _is_dataclass_type(tp):
            if not isinstance(value, dict):
                raise ConfigError(f"{key} is a section; set its fields, e.g. {key}.<field>=...")
            changes[name] = _apply(getattr(cfg, name), value, f"{key}.")
        else:
            changes[name] = _coerce(value, tp, key)
    return dataclasses.replace(cfg, **changes)


def parse_overrides(pairs: list[str]) -> dict[str, Any]:
    """``["a.b=1", "c=x"]`` -> ``{"a": {"b": "1"}, "c": "x"}``."""
    nested: dict[str, Any] = {}
    for pair in pairs:
        if "=" not in pair:
            raise ConfigError(f"--set expects key=value, got {pair!r}")
        key, value = pair.split("=", 1)
        parts = key.strip().split(".")
        node = nested
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ConfigError(f"--set {key}: {part} is not a section")
        node[parts[-1]] = value.strip()
    return nested


def resolve_config_path(name: str | Path) -> Path:
    """A config file path, or a name in configs/ (with or without .toml)."""
    path = Path(name)
    for candidate in (path, CONFIG_DIR / path, CONFIG_DIR / f"{path}.toml"):
        if candidate.is_file():
            return candidate
    if path.is_dir():
        raise ConfigError(f"config file {str(name)!r} is a folder; give a TOML file or a name in configs/")
    available = ", ".join(sorted(p.stem for p in CONFIG_DIR.glob("*.toml")))
    raise ConfigError(f"config file {str(name)!r} not found; configs/ has: {available}")


def load(
    config_file: str | Path | None = None,
    overrides: list[str] | None = None,
    base: Config | None = None,
    **fields: Any,
) -> Config:
    """``base`` (default: the defaults), then a TOML file, then ``key=value`` overrides, then fields."""
    cfg = base or Config()
    if config_file is not None:
        path = resolve_config_path(config_file)
        with open(path, "rb") as f:
            try:
                cfg = _apply(cfg, tomllib.load(f))
            except tomllib.TOMLDecodeError as e:
                raise ConfigError(f"{path}: not valid TOML: {e}") from None
            except UnicodeDecodeError:
                raise ConfigError(f"{path}: not a text file (a TOML config is UTF-8 text)") from None
    if overrides:
        cfg = _apply(cfg, parse_overrides(overrides))
    if fields:
        cfg = _apply(cfg, fields)
    validate(cfg)
    return cfg


def from_dict(data: dict[str, Any]) -> Config:
    """Rebuild a Config saved by :func:`to_dict`."""
    cfg = _apply(Config(), data)
    validate(cfg)
    return cfg


def concrete_dtype(name: str, backend: str) -> str:
    """``compute_dtype`` with ``auto`` resolved for a JAX backend (``jax.default_backend()``)."""
    if name != "auto":
        return name
    return "bfloat16" if backend == "gpu" else "float32"


def with_concrete_dtype(cfg: Config, backend: str) -> Config:
    speed = cfg.speed
    return dataclasses.replace(
        cfg, speed=dataclasses.replace(speed, compute_dtype=concrete_dtype(speed.compute_dtype, backend))
    )


def with_buffer_capacity(cfg: Config, capacity: int) -> Config:
    return dataclasses.replace(cfg, buffer=dataclasses.replace(cfg.buffer, capacity=capacity))


def to_dict(cfg: Config) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def to_json(cfg: Config) -> str:
    return json.dumps(to_dict(cfg), indent=2)


def need(ok: bool, message: str) -> None:
    """ConfigError(``message``) unless ``ok``."""
    if not ok:
        raise ConfigError(message)


# The largest count any array shape or step counter may hold (int32, JAX's default integer).
MAX_COUNT = 2**31 - 1
# Episodes per seed and evaluation: far past any use (the paper's 100), far below what fits.
MAX_EVAL_EPISODES = 1_000_000
_FLOAT32_MAX = 3.4028234663852886e38


def validate(cfg: Config) -> None:
    """Reject impossible values with a message naming the key."""
    validate_bounds(cfg)
    need(-(2**63) <= cfg.seed < 2**63, f"seed must fit in 64 bits, got {cfg.seed}")
    need(cfg.seeds >= 1, f"seeds must be >= 1, got {cfg.seeds}")
    need(cfg.first_seed >= 0, f"first_seed must be >= 0, got {cfg.first_seed}")
    need(
        cfg.speed.devices is None or cfg.speed.devices >= 1,
        f"speed.devices must be >= 1 or unset, got {cfg.speed.devices}",
    )
    need(cfg.steps >= 1, f"steps must be >= 1, got {cfg.steps}")
    need(cfg.batch_size >= 1, f"batch_size must be >= 1, got {cfg.batch_size}")
    need(cfg.warmup_steps >= 0, f"warmup_steps must be >= 0, got {cfg.warmup_steps}")
    need(cfg.speed.chunk_steps >= 1, f"speed.chunk_steps must be >= 1, got {cfg.speed.chunk_steps}")
    need(cfg.speed.scan_unroll >= 1, f"speed.scan_unroll must be >= 1, got {cfg.speed.scan_unroll}")
    need(cfg.eval_every >= 1, f"eval_every must be >= 1, got {cfg.eval_every}")
    need(
        cfg.eval_every % cfg.speed.chunk_steps == 0,
        f"speed.chunk_steps ({cfg.speed.chunk_steps}) must divide eval_every ({cfg.eval_every})",
    )
    need(cfg.checkpoint.every >= 1, f"checkpoint.every must be >= 1, got {cfg.checkpoint.every}")
    need(cfg.checkpoint.keep >= 1, f"checkpoint.keep must be >= 1, got {cfg.checkpoint.keep}")
    need(
        cfg.checkpoint.every_minutes >= 0,
        f"checkpoint.every_minutes must be >= 0, got {cfg.checkpoint.every_minutes}",
    )
    need(cfg.eval_episodes >= 1, f"eval_episodes must be >= 1, got {cfg.eval_episodes}")
    need(
        cfg.speed.compute_dtype in COMPUTE_DTYPES,
        f"speed.compute_dtype must be one of {', '.join(COMPUTE_DTYPES)}, got {cfg.speed.compute_dtype!r}",
    )
    need(
        cfg.speed.moment_dtype in MOMENT_DTYPES,
        f"speed.moment_dtype must be one of {', '.join(MOMENT_DTYPES)}, got {cfg.speed.moment_dtype!r}",
    )
    need(
        cfg.rnd.reward_scale in REWARD_SCALES,
        f"rnd.reward_scale must be one of {', '.join(REWARD_SCALES)}, got {cfg.rnd.reward_scale!r}",
    )
    need(cfg.disc.window >= 0, f"disc.window must be >= 0 (0: the whole buffer), got {cfg.disc.window}")
    need(
        cfg.disc.inputs in DISC_INPUTS,
        f"disc.inputs must be one of {', '.join(DISC_INPUTS)}, got {cfg.disc.inputs!r}",
    )
    need(
        cfg.disc.balance in DISC_BALANCES,
        f"disc.balance must be one of {', '.join(DISC_BALANCES)}, got {cfg.disc.balance!r}",
    )
    validate_learners(cfg)
    c = cfg.curriculum
    need(
        c.trial_end in TRIAL_ENDS,
        f"curriculum.trial_end must be one of {', '.join(TRIAL_ENDS)}, got {c.trial_end!r}",
    )
    for lambda1, lambda2 in lambda_groups(c):
        check_lambdas(lambda1, lambda2)
    need(0.0 <= cfg.lnt.safety <= 1.0, f"lnt.safety must lie in [0, 1], got {cfg.lnt.safety}")
    need(cfg.lnt.attempts >= 1, f"lnt.attempts must be >= 1, got {cfg.lnt.attempts}")
    for name in ("reset_steps", "forward_steps"):
        value = getattr(c, name)
        need(value is None or value >= 1, f"curriculum.{name} must be >= 1 or unset, got {value}")
    need(cfg.buffer.capacity >= 1, f"buffer.capacity must be >= 1, got {cfg.buffer.capacity}")


def validate_bounds(cfg: Config) -> None:
    """Numbers the arrays and float32 can hold (part of :func:`validate`)."""
    for key, value in _numbers(cfg):
        need(math.isfinite(value), f"{key} must be a finite number, got {value}")
        need(abs(value) <= _FLOAT32_MAX, f"{key} must fit in float32 (at most 3.4e38), got {value:g}")
    for key, value in _counts(cfg):
        need(value <= MAX_COUNT, f"{key} must be at most {MAX_COUNT:,} (it sizes arrays), got {value:,}")
    need(
        cfg.eval_episodes <= MAX_EVAL_EPISODES,
        f"eval_episodes must be at most {MAX_EVAL_EPISODES:,}, got {cfg.eval_episodes:,}",
    )


def validate_learners(cfg: Config) -> None:
    """The learners' values that cannot train (part of :func:`validate`)."""

    need(not cfg.reset.clip_target, "reset.clip_target must be false: the reset reward has no upper bound")
    need(cfg.rnd.std_window >= 1, f"rnd.std_window must be >= 1, got {cfg.rnd.std_window}")
    for section in ("forward", "reset"):
        s = getattr(cfg, section)
        need(0 < s.learning_rate <= 1, f"{section}.learning_rate must lie in (0, 1], got {s.learning_rate:g}")
        need(0.0 <= s.discount <= 1.0, f"{section}.discount must lie in [0, 1]")
        need(0.0 < s.tau <= 1.0, f"{section}.tau must lie in (0, 1]")
        need(s.alpha >= 0.0, f"{section}.alpha must be >= 0")
        for beta in ("adam_b1", "adam_b2"):
            need(
                0.0 <= getattr(s, beta) < 1.0, f"{section}.{beta} must lie in [0, 1), got {getattr(s, beta)}"
            )
    for section in ("rnd", "disc"):
        rate = getattr(cfg, section).learning_rate
        need(0 < rate <= 1, f"{section}.learning_rate must lie in (0, 1], got {rate:g}")
    need(cfg.rnd.embedding_size >= 1, f"rnd.embedding_size must be >= 1, got {cfg.rnd.embedding_size}")
    for section in ("forward", "reset", "rnd", "disc"):
        sizes = getattr(cfg, section).hidden_sizes
        need(len(sizes) >= 1 and all(w >= 1 for w in sizes), f"{section}.hidden_sizes must be positive")


def _counts(cfg, prefix: str = ""):
    """(key, value) of every integer set in ``cfg`` but the seed (tuples' items too)."""
    for f in dataclasses.fields(cfg):
        value, key = getattr(cfg, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            yield from _counts(value, f"{key}.")
        elif isinstance(value, int) and not isinstance(value, bool) and key != "seed":
            yield key, value
        elif isinstance(value, tuple):
            yield from ((key, v) for v in value if isinstance(v, int) and not isinstance(v, bool))


def _numbers(cfg, prefix: str = ""):
    """(key, value) of every float set in ``cfg`` (tuples' items too), for the finiteness check."""
    for f in dataclasses.fields(cfg):
        value, key = getattr(cfg, f.name), f"{prefix}{f.name}"
        if dataclasses.is_dataclass(value):
            yield from _numbers(value, f"{key}.")
        elif isinstance(value, float):
            yield key, value
        elif isinstance(value, tuple):
            yield from ((key, v) for v in value if isinstance(v, float))


def lambda_groups(c: CurriculumConfig) -> list[tuple[float | None, float | None]]:
    """The (lambda1, lambda2) ranges trained side by side: one without a sweep."""
    n1, n2 = len(c.sweep_lambda1), len(c.sweep_lambda2)
    if n1 and n2 and n1 != n2:
        raise ConfigError(
            f"--sweep curriculum.lambda1 has {n1} values and curriculum.lambda2 {n2}; "
            "paired sweeps need equal counts"
        )
    n = max(n1, n2, 1)
    lambda1 = c.sweep_lambda1 or (c.lambda1,) * n
    lambda2 = c.sweep_lambda2 or (c.lambda2,) * n
    return list(zip(lambda1, lambda2, strict=True))


def range_name(lambda1: float | None, lambda2: float | None) -> str:
    """'0.3/0.7', or 'none' for the range without a discriminator check."""
    if lambda1 is None or lambda1 != lambda1:  # None or NaN
        return "none"
    return f"{lambda1:g}/{lambda2:g}"


def check_lambdas(lambda1: float | None, lambda2: float | None) -> None:
    """A success-probability range: 0 <= lambda1 <= lambda2 <= 1, or both none."""
    if (lambda1 is None) != (lambda2 is None):
        raise ConfigError("curriculum.lambda1 and lambda2 must both be none (no check) or both be set")
    if lambda1 is None:
        return
    if not 0.0 <= lambda1 <= 1.0:
        raise ConfigError(f"curriculum.lambda1 must lie in [0, 1], got {lambda1}")
    if not 0.0 <= lambda2 <= 1.0:
        raise ConfigError(f"curriculum.lambda2 must lie in [0, 1], got {lambda2}")
    if lambda1 > lambda2:
        raise ConfigError(f"curriculum.lambda1 ({lambda1}) must be <= lambda2 ({lambda2})")


@dataclasses.dataclass(frozen=True)
class Derived:
    """Values that follow from the config and the env."""

    reset_steps: int
    forward_steps: int
    buffer_capacity: int


def get_key(cfg: Config, key: str) -> Any:
    value = cfg
    for part in key.split("."):
        value = getattr(value, part)
    return value


def buffer_capacity(cfg: Config) -> int:
    """Transitions each buffer of a seed allocates: no more than the run has steps."""
    return min(cfg.buffer.capacity, cfg.steps)


def derived(cfg: Config, max_episode_steps: int) -> Derived:
    c = cfg.curriculum
    forward_steps = c.forward_steps or max_episode_steps
    capacity = buffer_capacity(cfg)
    if capacity < forward_steps:
        raise ConfigError(
            f"buffer.capacity ({cfg.buffer.capacity}) and steps ({cfg.steps}) must be at least "
            f"the forward phase length ({forward_steps}), so one trial fits its buffer"
        )
    return Derived(
        reset_steps=c.reset_steps or max_episode_steps,
        forward_steps=forward_steps,
        buffer_capacity=capacity,
    )
