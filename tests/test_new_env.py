"""The add-an-env recipe, followed for a toy env: one class (here, in place of a file in ``envs/``)
and one registry entry, and then the contract test, training, evaluation and plots take it as they
take the mazes."""

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from test_env_contract import check_contract

import envs
from arl_jax import evaluate, plot, train
from envs.base import Env, EnvState

SLIDER_XML = """
<mujoco model="slider">
  <option timestep="0.02"/>
  <worldbody>
    <body name="cart">
      <joint name="x" type="slide" axis="1 0 0" limited="true" range="-1 1" damping="1"/>
      <geom type="sphere" size="0.05" mass="1"/>
    </body>
  </worldbody>
  <actuator><motor joint="x" gear="5" ctrllimited="true" ctrlrange="-1 1"/></actuator>
</mujoco>
"""
GOAL, START, RADIUS = 0.8, -0.8, 0.1


class Slider(Env):
    """A mass on a rail from -1 to 1 m, pushed by one motor: the goal is at 0.8, the initial state
    at -0.8. Observation (x, vx), action the motor's command."""

    name = "slider"
    observation_size = 2
    action_size = 1
    max_episode_steps = 50
    n_substeps = 2

    def __init__(self):
        super().__init__(SLIDER_XML)

    def _observe(self, data) -> jax.Array:
        return jnp.concatenate([data.qpos, data.qvel])

    def success(self, state: EnvState) -> jax.Array:
        return jnp.abs(state.obs[0] - GOAL) <= RADIUS

    def goal_distance(self, state: EnvState) -> jax.Array:
        return jnp.abs(state.obs[0] - GOAL)

    def in_initial_region(self, state: EnvState) -> jax.Array:
        return jnp.abs(state.obs[0] - START) <= RADIUS

    def at(self, x: jax.Array) -> EnvState:
        return self.set_state(jnp.reshape(x, (1,)), jnp.zeros(1))

    def sample_valid_state(self, key: jax.Array) -> EnvState:
        return self.at(jax.random.uniform(key, minval=-1.0, maxval=1.0))

    def sample_initial_state(self, key: jax.Array) -> EnvState:
        return self.at(START + jax.random.uniform(key, minval=-0.05, maxval=0.05))

    def probe_states(self) -> tuple[EnvState, dict]:
        xs = np.linspace(-1.0, 1.0, 21, dtype=np.float32)
        grid = {"x": xs, "y": np.zeros(1, np.float32), "free": np.ones((1, len(xs)), bool), "x_label": "x"}
        return jax.vmap(self.at)(jnp.asarray(xs)), grid


@pytest.fixture
def registered(monkeypatch):
    """The one registry line (``envs/__init__.py``'s ``_REGISTRY``), as a user would add it."""
    monkeypatch.setitem(envs._REGISTRY, "slider", Slider)


@pytest.mark.heavy  # a new env compiled end to end (about 90 s on two cores): run after the default suite
def test_a_new_env_is_one_class_and_one_registry_line(registered, tmp_path):
    assert "slider" in envs.names()
    check_contract(envs.make("slider"), "slider", (2, 1, 50, 0.04))

    out = tmp_path / "run"
    argv = ["--config", "tiny", "--env", "slider", "--out", str(out), "--no-progress"]
    assert train.main([*argv, "--sweep", "method=ours,r3l,lnt,reset_rl,oracle_rl"]) == 0
    rows = [json.loads(line) for line in (out / "metrics.jsonl").read_text().splitlines()]
    assert {r["method"] for r in rows} == {"ours", "r3l", "lnt", "reset_rl", "oracle_rl"}
    last = [r for r in rows if r["step"] == 400]
    assert len(last) == 10 and all(0.0 <= r["eval/success_rate"] <= 1.0 for r in last)
    # The trials ran on the slider: the episodic methods' every 50 steps (tiny's T_forward), each
    # with its manual reset; the starts measured by the slider's goal distance.
    episodic = [r for r in last if r["method"] in ("reset_rl", "oracle_rl")]
    assert all(r["curriculum/trials"] == r["curriculum/manual_resets"] == 400 // 50 for r in episodic)
    assert all(r["curriculum/trials"] >= 1 for r in last)
    starts = [r["curriculum/start_distance"] for r in last if r["curriculum/start_distance"] is not None]
    assert starts and all(0.0 <= d <= 1.8 + 1e-6 for d in starts)
    assert len(list((out / "curriculum_grid").glob("step_*.npy"))) == 3
    assert evaluate.main([str(out), "--episodes", "4"]) == 0
    assert plot.main([str(out), "--out", str(tmp_path / "plots")]) == 0
    assert (tmp_path / "plots" / "curriculum_run_ours.png").is_file()
