"""antmaze_4way: standing, walls, long random rollouts, agreement with C MuJoCo (its contract:
test_env_contract.py)."""

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
import pytest
from physics import converged_steps, mjx_steps, record

import envs

ENV = envs.make("antmaze_4way")


STEPS = 600  # every single-ant test below shares one compiled rollout of this length


@jax.jit
def rollout(state, actions):
    """One ant stepped through ``actions`` ``[STEPS, 8]``; observations ``[STEPS, 29]``."""

    def body(s, a):
        s = ENV.step(s, a)
        return s, s.obs

    return jax.lax.scan(body, state, actions)


def random_actions(seed, steps=STEPS):
    return jax.random.uniform(jax.random.PRNGKey(seed), (steps, 8), minval=-1, maxval=1)


def test_600_random_steps_stay_finite_and_upright_is_logged():
    final, obs = rollout(ENV.reset(jax.random.PRNGKey(0)), random_actions(0))
    assert np.isfinite(np.asarray(obs)).all() and bool(ENV.is_finite(final))
    assert set(ENV.diagnostics(final)) == {"flipped"}


def test_standing_still_under_zero_action():
    env = ENV
    state = env.at_rest(jnp.asarray(env.maze.cell_xy(1, 1)))
    _, obs = rollout(state, jnp.zeros((STEPS, 8)))
    xyz = np.asarray(obs[:, :3])
    # Without torque the ankles sag to their 30-degree limits within ~20 s, then nothing moves.
    settled = xyz[400:]
    assert np.ptp(settled[:, 2]) < 1e-3  # no sinking
    assert np.abs(settled[:, :2] - env.maze.cell_xy(1, 1)).max() < 1e-2  # no drifting
    assert settled[-1, 2] > 0.3  # on its legs: the torso (radius 0.25) is off the floor


def test_a_wall_stops_a_pushed_ant():
    env = ENV
    # Cell (1, 1) is centred at y = 20; the wall row above it starts at y = 22.
    state = env.at_rest(jnp.asarray(env.maze.cell_xy(1, 1)))
    push = jnp.zeros_like(state.data.xfrc_applied).at[1, 1].set(30.0)  # 30 N on the torso, +y
    state = state.replace(data=state.data.replace(xfrc_applied=push))  # persists across steps
    _, obs = rollout(state, random_actions(1))
    y = np.asarray(obs[:, 1])
    assert y.max() > 21.0  # the push really drove it to the wall
    assert y.max() < 22.0 - 0.25 + 0.05  # the torso sphere never entered the wall


def random_batch_rollout(n, steps):
    env = ENV
    state = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(2), n))
    random = lambda k, s: jax.random.uniform(k, (n, 8), minval=-1, maxval=1)  # noqa: E731

    @jax.jit
    def run(state, key):
        def body(s, k):
            s = jax.vmap(env.step)(s, random(k, s))
            return s, (jax.vmap(env.is_finite)(s), jax.vmap(env.flipped)(s))

        return jax.lax.scan(body, state, jax.random.split(key, steps))

    state, (finite, flipped) = run(state, jax.random.PRNGKey(3))
    print(f"random actions, {n} x {steps} steps: on its back {float(jnp.mean(flipped)):.4f} of steps")
    assert bool(jnp.all(finite)) and np.isfinite(np.asarray(state.obs)).all()
    # Uniform random torques rarely flip the ant (0.2% of steps: git show bb5d0fd:benchmarks/RESULTS.md).
    assert float(jnp.mean(flipped)) < 0.05
    assert bool(jnp.all(env.maze.in_free_cell(state.obs[:, :2])))


@pytest.mark.slow  # the 600 random steps above cover the default run
def test_random_actions_stay_finite():
    random_batch_rollout(n=100, steps=200)


@pytest.mark.slow
def test_random_actions_for_100k_steps_stay_finite():
    random_batch_rollout(n=200, steps=500)


def test_goal_valid_and_initial_states():
    env = ENV
    assert bool(env.success(env.at_rest(env.goal_xy)))
    assert bool(env.success(env.at_rest(env.goal_xy + jnp.array([0.0, 0.45]))))
    assert not bool(env.success(env.at_rest(env.goal_xy + jnp.array([0.0, 0.6]))))
    states = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(4), 2000))
    xy = np.asarray(states.obs[:, :2])
    cells = {env.maze.xy_cell(p) for p in xy}
    assert cells == set(env.maze.free_cells)
    assert np.abs(xy - np.round(xy / 4.0) * 4.0).max() <= 0.25 + 1e-5
    assert np.all(np.asarray(states.obs[:, 2]) == np.float32(0.6))
    assert np.all(np.asarray(states.obs[:, 15:]) == 0)  # at rest
    assert not bool(jnp.any(jax.vmap(env.flipped)(states)))
    initial = jax.vmap(env.sample_initial_state)(jax.random.split(jax.random.PRNGKey(5), 100))
    assert env.maze.farthest_cell == (1, 1)
    assert np.abs(np.asarray(initial.obs[:, :2]) - env.maze.cell_xy(1, 1)).max() <= 0.25 + 1e-5
    assert bool(jnp.all(jax.vmap(env.in_initial_region)(initial)))


def test_mjx_matches_c_mujoco_over_the_first_steps():
    env = ENV
    model = mujoco.MjModel.from_xml_string(env.xml)
    data = mujoco.MjData(model)
    state = env.at_rest(jnp.asarray(env.maze.cell_xy(1, 1)))
    data.qpos[:] = np.asarray(state.data.qpos)
    actions = np.asarray(random_actions(2))
    _, obs = rollout(state, jnp.asarray(actions))
    worst = 0.0
    for t in range(5):
        data.ctrl[:] = actions[t]
        for _ in range(env.n_substeps):
            mujoco.mj_step(model, data)
        worst = max(worst, np.abs(np.asarray(obs[t, :15]) - data.qpos).max())
    # Contact-rich walking is chaotic (float32 against float64): the two drift apart by ~0.2 after
    # 2 s; over the first 0.25 s they must agree, which a model-level difference would break.
    assert worst < 0.03


@pytest.mark.heavy  # two solver settings compiled (about 40 s on two cores): run after the default suite
def test_one_line_search_step_does_what_four_did():
    """From states of random walking (most in contact), the ant's one warm-started line-search step
    is as close to C MuJoCo's converged solve (100 iterations, 50 line-search steps) over an env
    step as brax's four were (why antmaze allows one: under vmap MJX runs every allowed one)."""
    solver = 'iterations="1" ls_iterations="1"'
    model, rng = ENV.mj_model, np.random.default_rng(0)
    data = mujoco.MjData(model)
    states, in_contact = [], 0
    for i in range(4):
        mujoco.mj_resetData(model, data)
        data.qpos[:] = np.asarray(ENV.sample_valid_state(jax.random.PRNGKey(i)).data.qpos)
        for t in range(120):
            if t % 10 == 0:
                data.ctrl[:] = rng.uniform(-1.0, 1.0, 8)
            mujoco.mj_step(model, data)
            if t % 10 == 9:
                states.append(record(data))
                in_contact += data.ncon > 0
    assert in_contact > len(states) / 2
    steps = ENV.n_substeps
    expected = converged_steps(ENV.xml, solver, states, steps)
    one = mjx_steps(ENV.xml, states, steps)
    four = mjx_steps(ENV.xml.replace('ls_iterations="1"', 'ls_iterations="4"'), states, steps)
    error_one, error_four = (np.abs(x - expected).mean() for x in (one, four))
    assert error_one < 1.05 * error_four + 1e-6
