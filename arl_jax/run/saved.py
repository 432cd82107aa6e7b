"""A saved run's config.json: read back (an older one through ``compat``), rebuilt as a Config, and
compared with the config a resume asks for."""

from __future__ import annotations

import json
from pathlib import Path

from arl_jax.config import Config, ConfigError, from_dict, get_key, with_buffer_capacity
from arl_jax.run import compat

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
    """A run directory's config.json in today's format (``compat.upgrade``). ConfigError if it is no run."""
    path = Path(run_dir) / "config.json"
    if not path.is_file():
        raise ConfigError(f"{run_dir} is not a run directory (no config.json)")
    try:
        meta = json.loads(path.read_text())
        meta["config"]
    except (ValueError, KeyError, TypeError) as e:
        raise ConfigError(f"{path} is damaged ({e}); restore it, or train in a new --out") from None
    return compat.upgrade(meta)


def saved_run(run_dir: Path) -> tuple[Config, Config]:
    """A run directory's saved config, and the same with ``buffer.capacity`` pinned to the buffers
    it allocated (so restoring with more steps never grows them). ConfigError if it is no run."""
    meta = read_meta(run_dir)
    saved = from_dict(meta["config"])
    return saved, with_buffer_capacity(saved, meta["derived"]["buffer_capacity"])


def shape_differences(old: Config, new: Config) -> list[str]:
    """What differs between two configs in ways a saved train state cannot follow."""
    return [
        f"{k}: {get_key(old, k)!r} -> {get_key(new, k)!r}"
        for k in SHAPE_KEYS
        if get_key(old, k) != get_key(new, k)
    ]
