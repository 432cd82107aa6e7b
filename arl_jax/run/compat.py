"""Older run directories read as today's: every conversion of an old config.json or checkpoint in
one place. A run's config.json records its ``format`` (:data:`FORMAT`); one without it was written
before 2026-12-24 and goes through :func:`upgrade`. A checkpoint's arrays carry no version: an old one
is told by its shapes (:func:`is_old_rows`) and its missing leaves (:data:`ADDED_LEAVES`)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

import envs
from arl_jax.config import Config
from envs.maze import LAYOUTS

FORMAT = 3  # config.json's format: 2 from 2026-12-24, 3 from 2026-12-25

# Keys an older run's config.json may hold that no longer exist: speed options that never changed
# what was learned (benchmarks/RESULTS.md): the learners' stacked pass (stack_learners) and the
# acting role's layouts before role slots (stack_roles, role_slots).
RETIRED_KEYS = ("stack_learners", "stack_roles", "speed.stack_roles", "speed.role_slots")

# On 2026-12-18 the point-mass mazes took Table II's scale under the paper's names; the layouts runs
# had used until then went on as these envs. A run written before has no layout in its meta's env.
RENAMED_ENVS = {
    "maze2d_1way": "maze2d_1way_long",
    "maze2d_2way": "maze2d_2way_long",
    "maze2d_4way": "maze2d_4way_long",
}

# On 2026-12-24 the claw's (and the ant's) default physics got larger steps, and the config a
# ``physics`` section (impl auto); a run saved before trained on these, pinned so that it resumes
# and evaluates on the physics it learned on.
PHYSICS_BEFORE_2026_12_24 = {
    name: dict(impl="jax", substeps=substeps, integrator="euler", iterations=iters, ls_iterations=iters)
    for name, substeps, iters in (("antmaze_4way", 5, 1), ("dclaw_pose", 20, 1), ("dclaw_turn", 40, 2))
}

# Format 3: on 2026-12-25 dclaw_turn took the paper's start (the valve anywhere); ROBEL's (the valve at
# 0), which it had until then, went on as dclaw_turn_robel_start.
RENAMED_ENVS_FORMAT_3 = {"dclaw_turn": "dclaw_turn_robel_start", "dclaw_turn_any_start": "dclaw_turn"}

# Leaves added to the TrainState after checkpoints were first written, and the value a checkpoint
# without one restores them with (as a fresh state has it; diagnostics only, nothing training reads).
ADDED_LEAVES = {".curriculum.start_prob": np.nan}


def upgrade(meta: dict) -> dict:
    """A run's config.json as today's format: unchanged where it records :data:`FORMAT`."""
    written = meta.get("format", 1)
    if written >= FORMAT:
        return meta
    if written < 2:
        meta = _from_format_1(meta)
    config = dict(meta["config"])
    env = config.get("env", Config.env)
    config["env"] = RENAMED_ENVS_FORMAT_3.get(env, env)
    return {**meta, "config": config, "format": FORMAT}


def _from_format_1(meta: dict) -> dict:
    """A config.json written before 2026-12-24 (no ``format``) as format 2."""
    config = without_retired(meta["config"])
    env = config.get("env", Config.env)
    recorded = meta.get("env", {}).get("layout") if isinstance(meta.get("env"), dict) else None
    if env in RENAMED_ENVS and recorded is None:
        config["env"] = RENAMED_ENVS[env]
    elif isinstance(recorded, list) and env.startswith("maze2d_"):
        config["env"] = maze_env_of(env, recorded)
    forward = config.get("forward")
    if isinstance(forward, dict) and "scale_alpha_by_action_size" not in forward:
        # Before 2026-12-24's forward.scale_alpha_by_action_size (on by default since): Table I's alpha.
        config["forward"] = {**forward, "scale_alpha_by_action_size": False}
    if "physics" not in config:
        config["physics"] = PHYSICS_BEFORE_2026_12_24.get(env, {"impl": "jax"})
    return {**meta, "config": config}


def without_retired(config: dict) -> dict:
    """A saved config's dict without :data:`RETIRED_KEYS` (dotted: a section's field)."""
    config = {k: v for k, v in config.items() if k not in RETIRED_KEYS}
    for key in RETIRED_KEYS:
        section, _, name = key.partition(".")
        if name and isinstance(config.get(section), dict):
            config[section] = {k: v for k, v in config[section].items() if k != name}
    return config


def maze_env_of(env: str, recorded_layout: list[str]) -> str:
    """The point-mass env a run recorded as ``env`` with ``recorded_layout`` trained on: ``env``, or
    the name its layout has taken since (on 2026-12-22 maze2d_4way's plus became maze2d_4way_plus, then
    its diamond maze2d_4way_diamond)."""
    registered = set(envs.names())
    for name, rows in LAYOUTS.items():
        if list(rows) == list(recorded_layout) and f"maze2d_{name}" in registered:
            return f"maze2d_{name}"
    return env


def is_old_rows(name: str, saved: tuple | None, wanted: tuple) -> bool:
    """A buffer's rows saved before they gained their ``step`` and ``decisive`` columns (2026-12-18)."""
    if not name.endswith("_buffer.rows") or saved is None:
        return False
    return tuple(saved[:-1]) == tuple(wanted[:-1]) and saved[-1] + 2 == wanted[-1]


def with_new_columns(rows):
    """Old rows (..., trial, label) as today's (..., trial, step, label, decisive), the two new columns 0:
    ``disc.balance=trial`` then draws an old transition as the paper's sampling does (itself)."""
    zeros = jnp.zeros(rows.shape[:-1] + (1,), rows.dtype)
    return jnp.concatenate([rows[..., :-1], zeros, rows[..., -1:], zeros], axis=-1)
