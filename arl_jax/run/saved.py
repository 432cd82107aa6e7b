"""A saved run's config.json: read back (with what older runs recorded differently), rebuilt as a
Config, and compared with the config a resume asks for."""

from __future__ import annotations

import json
from pathlib import Path

import envs
from arl_jax.config import Config, ConfigError, from_dict, get_key, with_buffer_capacity
from envs.maze import LAYOUTS

# Keys an older run's config.json may hold that no longer exist: speed options that never changed
# what was learned (benchmarks/RESULTS.md). stack_learners: the learners' stacked pass, slower on
# the card than the plain updates and removed. stack_roles (top-level before it moved to speed) and
# role_slots: one update of the acting role, its learner chosen per step or held in role slots; the
# slots were faster on the card at 10 and 100 seeds and are the only layout since 2026-12-22.
RETIRED_KEYS = ("stack_learners", "stack_roles", "speed.stack_roles", "speed.role_slots")


def without_retired(config: dict) -> dict:
    """A saved config's dict without :data:`RETIRED_KEYS` (dotted: a section's field)."""
    config = {k: v for k, v in config.items() if k not in RETIRED_KEYS}
    for key in RETIRED_KEYS:
        section, _, name = key.partition(".")
        if name and isinstance(config.get(section), dict):
            config[section] = {k: v for k, v in config[section].items() if k != name}
    return config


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


# A run saved before 2026-12-24's forward.scale_alpha_by_action_size (on by default since) used
# Table I's alpha as is: read_meta pins it off.


# What a saved train state's shapes depend on: a resume may not change these.
SHAPE_KEYS = (
    "env",
    "seeds",
    "first_seed",
    "curriculum.sweep_lambda1",
    "curriculum.sweep_lambda2",
    "forward.hidden_sizes",
    "reset.hidden_sizes",
    "rnd.hidden_sizes",
    "rnd.embedding_size",
    "disc.hidden_sizes",
    "method",
    "sweep_method",
)


def read_meta(run_dir: Path) -> dict:
    """A run directory's config.json, with a run from before the maze resize (no layout recorded)
    pointed at the env it actually trained on. ConfigError if it is no run."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    try:
        meta = json.loads(path.read_text())
        meta["config"]
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{path} is damaged ({e}); restore it, or train in a new --out") from None
    env = meta["config"].get("env", Config.env)
    recorded = meta.get("env", {}).get("layout") if isinstance(meta.get("env"), dict) else None
    if env in RENAMED_ENVS and recorded is None:
        meta["config"] = {**meta["config"], "env": RENAMED_ENVS[env]}
    elif isinstance(recorded, list) and env.startswith("maze2d_"):
        meta["config"] = {**meta["config"], "env": maze_env_of(env, recorded)}
    forward = meta["config"].get("forward")
    if isinstance(forward, dict) and "scale_alpha_by_action_size" not in forward:
        meta["config"] = {**meta["config"], "forward": {**forward, "scale_alpha_by_action_size": False}}
    if "physics" not in meta["config"]:
        meta["config"] = {**meta["config"], "physics": PHYSICS_BEFORE_2026_12_24.get(env, {"impl": "jax"})}
    return meta


def maze_env_of(env: str, recorded_layout: list[str]) -> str:
    """The point-mass env a run recorded as ``env`` with ``recorded_layout`` trained on: ``env``, or
    the name its layout has taken since (on 2026-12-22 maze2d_4way's plus became maze2d_4way_plus, then
    its diamond maze2d_4way_diamond)."""
    registered = set(envs.names())
    for name, rows in LAYOUTS.items():
        if list(rows) == list(recorded_layout) and f"maze2d_{name}" in registered:
            return f"maze2d_{name}"
    return env


def saved_run(run_dir: Path) -> tuple[Config, Config]:
    """A run directory's saved config, and the same with ``buffer.capacity`` pinned to the buffers
    it allocated (so restoring with more steps never grows them). ConfigError if it is no run."""
    meta = read_meta(run_dir)
    saved = from_dict(without_retired(meta["config"]))
    return saved, with_buffer_capacity(saved, meta["derived"]["buffer_capacity"])


def shape_differences(old: Config, new: Config) -> list[str]:
    """What differs between two configs in ways a saved train state cannot follow."""
    return [
        f"{k}: {get_key(old, k)!r} -> {get_key(new, k)!r}"
        for k in SHAPE_KEYS
        if get_key(old, k) != get_key(new, k)
    ]
