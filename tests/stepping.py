"""Shared by the tests: a one-seed trainer on the tiny config stepped one step at a time (as a run's
chunk steps), and a run directory's metric rows."""

import functools
import json

import jax
import jax.numpy as jnp
import numpy as np

from arl_jax import config as config_lib
from arl_jax.algorithm import chunk as chunk_lib
from arl_jax.algorithm.trainer import Trainer

T_RESET, T_FORWARD = 5, 7


def make(method="ours", *overrides, warmup=10000, env=None):
    """A jitted single-seed step and its initial state. A long warm-up means random actions and no
    updates, so learners stay as a test sets them; ``env`` replaces the config's env."""
    cfg = config_lib.load(
        "tiny",
        [
            f"method={method}",
            f"curriculum.reset_steps={T_RESET}",
            f"curriculum.forward_steps={T_FORWARD}",
            f"warmup_steps={warmup}",
            "seeds=1",
            *overrides,
        ],
    )
    trainer = Trainer(cfg, env)
    # The step as a run's chunk runs it (its role layout); test_trainer checks it against the plain step.
    jitted = jax.jit(lambda state: chunk_lib.one_step(trainer, state))
    device = jax.devices()[0]

    def step(state):
        # Committed inputs, as the step's own outputs are: a state a test builds or edits op by op is
        # uncommitted, and jit compiles once per pattern of committed leaves.
        return jitted(jax.device_put(state, device))

    return trainer, step, fresh_state(trainer)


def fresh_state(trainer, method=0):
    """A fresh single-seed state (seed key 0) of ``method``'s index, built by one compiled program
    (op by op it takes longer than the compile)."""
    return _init_program(trainer)(jax.random.PRNGKey(0), jnp.int32(method))


@functools.lru_cache(maxsize=16)
def _init_program(trainer):
    return jax.jit(lambda key, method: trainer.init(key, method=method))


def constant_output(params, value):
    """A copy of one MLP's parameters (the Flax tree of a module holding one MLP, vmapped or not) that
    outputs ``value`` everywhere: its last layer's kernel zeroed and its bias set."""
    params = jax.tree.map(lambda x: x, params)
    (inner,) = params["params"].values()
    last = max(inner, key=lambda name: int(name.split("_")[1]))
    inner[last] = {
        "kernel": jnp.zeros_like(inner[last]["kernel"]),
        "bias": jnp.full_like(inner[last]["bias"], value),
    }
    return params


def run_steps(step, state, n):
    """``n`` steps; the metrics of each, stacked ``[n]``."""
    history = []
    for _ in range(n):
        state, metrics = step(state)
        history.append(jax.device_get(metrics))
    return state, {k: np.array([h[k] for h in history]) for k in history[0]}


def metric_rows(path):
    """A metrics.jsonl's rows without the fields that depend on wall time."""
    out = []
    for line in path.read_text().splitlines():
        row = json.loads(line)
        row.pop("time"), row.pop("seed_steps_per_second")
        out.append(row)
    return out


def with_constant_disc(state, logit):
    """Make C(s, a) = sigmoid(logit) everywhere."""
    return state.replace(disc=state.disc.replace(params=constant_output(state.disc.params, logit)))
