"""The env contract (envs.base.Env), once for every env: sizes, pure compiled methods, states of one
shape whatever made them, and probe grids."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs

# observation size, action size, episode steps (T_forward and T_reset by default), control step (s)
SIZES = {
    "maze2d_umaze": (4, 2, 500, 0.01),
    "maze2d_1way": (4, 2, 500, 0.01),
    "maze2d_2way": (4, 2, 500, 0.01),
    "maze2d_4way": (4, 2, 500, 0.01),
    "maze2d_4way_diamond": (4, 2, 500, 0.01),
    "maze2d_4way_plus": (4, 2, 500, 0.01),
    "maze2d_4way_room": (4, 2, 500, 0.01),
    "maze2d_4way_room_tail": (4, 2, 500, 0.01),
    "maze2d_1way_long": (4, 2, 500, 0.01),
    "maze2d_2way_long": (4, 2, 500, 0.01),
    "maze2d_4way_long": (4, 2, 500, 0.01),
    "antmaze_4way": (29, 8, 2000, 0.05),
    "dclaw_pose": (27, 9, 80, 0.05),
    "dclaw_turn": (21, 9, 40, 0.1),
    "dclaw_turn_robel_start": (21, 9, 40, 0.1),
}


def test_every_env_is_listed():
    assert sorted(envs.names()) == sorted(SIZES)
    with pytest.raises(ValueError, match="maze2d_1way"):
        envs.make("maze3d")


# The screened 4way layouts and the _long mazes are the point mass of maze2d_1way/2way/4way in other
# layouts (the layouts' own checks are tests/test_envs.py's, without a compile): slow.
SAME_CLASS = {"maze2d_4way_diamond", "maze2d_4way_plus", "maze2d_4way_room", "maze2d_4way_room_tail"}
SAME_CLASS |= {n for n in SIZES if n.endswith("_long")} | {"dclaw_turn_robel_start"}


@pytest.mark.parametrize(
    "name", [pytest.param(n, marks=pytest.mark.slow) if n in SAME_CLASS else n for n in sorted(SIZES)]
)
def test_the_contract(name):
    check_contract(envs.make(name), name, SIZES[name])


def check_contract(env: envs.Env, name: str, sizes: tuple[int, int, int, float]) -> None:
    """Every requirement of ``envs.base.Env`` on ``env``, registered as ``name`` with ``sizes``
    (``SIZES``' columns); a new env passes it before anything trains on it."""
    obs_size, act_size, horizon, dt = sizes
    assert (env.observation_size, env.action_size, env.max_episode_steps) == (obs_size, act_size, horizon)
    assert env.dt == pytest.approx(dt)
    assert env.describe()["name"] == name

    # reset and step compile once: what step returns has the shapes and dtypes of what it was given.
    chex.clear_trace_counter()  # the counts are kept per function, across the parametrised envs
    reset = jax.jit(chex.assert_max_traces(env.reset, n=1))
    step = jax.jit(chex.assert_max_traces(env.step, n=1))
    state = reset(jax.random.PRNGKey(0))
    reset(jax.random.PRNGKey(1))
    assert state.obs.shape == (obs_size,)
    actions = jax.random.uniform(jax.random.PRNGKey(2), (3, act_size), minval=-2.0, maxval=2.0)
    for action in actions:  # outside [-1, 1] too: step clips
        state = step(state, action)
    assert np.isfinite(np.asarray(state.obs)).all() and bool(env.is_finite(state))

    # A manual reset selects between a stepped state and a sampled one: same pytree, shapes, dtypes.
    keys = jax.random.split(jax.random.PRNGKey(3), 8)
    for sampler in (env.sample_valid_state, env.sample_initial_state):
        sampled = jax.jit(jax.vmap(sampler))(keys)
        chex.assert_trees_all_equal_shapes_and_dtypes(jax.tree.map(lambda x: x[0], sampled), state)
        assert bool(jnp.all(jax.vmap(env.is_finite)(sampled)))
    assert bool(jnp.all(jax.vmap(env.in_initial_region)(sampled)))  # the initial distribution's
    for flag in (env.success(state), env.in_initial_region(state), *env.diagnostics(state).values()):
        assert flag.shape == () and flag.dtype == jnp.bool_
    assert env.reward(state) == env.success(state).astype(jnp.float32)
    # How far from the goal: a float32 scalar, never negative.
    distance = jax.jit(jax.vmap(env.goal_distance))(sampled)
    assert distance.shape == (8,) and distance.dtype == jnp.float32 and bool(jnp.all(distance >= 0))

    probe, grid = env.probe_states()
    assert grid["free"].shape == (len(grid["y"]), len(grid["x"])) and grid["free"].dtype == bool
    assert probe.obs.shape == (int(grid["free"].sum()), obs_size)


@pytest.mark.parametrize(
    "name",  # the ant's and the claw's compiles take about 30 s each: slow; the smallest maze's less
    [
        "maze2d_1way",
        pytest.param("antmaze_4way", marks=pytest.mark.slow),
        pytest.param("dclaw_turn", marks=pytest.mark.slow),
    ],
)
def test_carrying_the_integration_state_steps_exactly_as_carrying_all_of_mjx_data(name):
    """An env keeps only ``Physics`` between steps; stepping the full MJX data instead (the next
    step's inputs and every derived quantity) must give the same states, bit for bit."""
    env = envs.make(name)
    mjx = envs.base.mjx
    n, steps = 8, 10
    start = jax.vmap(env.sample_valid_state)(jax.random.split(jax.random.PRNGKey(0), n))
    actions = jax.random.uniform(jax.random.PRNGKey(1), (steps, n, env.action_size), minval=-1, maxval=1)

    def full_step(data, action):  # Env.step before it kept only Physics
        data = data.replace(ctrl=env._ctrl(envs.Physics.of(data), jnp.clip(action, -1, 1)))
        physics_step = lambda d, _: (env._post_physics(mjx.step(env.mjx_model, d)), None)  # noqa: E731
        data, _ = jax.lax.scan(physics_step, data, None, length=env.n_substeps)
        return data, jnp.concatenate([data.qpos, data.qvel])

    def lean_step(state, action):
        state = env.step(state, action)
        return state, jnp.concatenate([state.data.qpos, state.data.qvel])

    full_data = jax.vmap(env.mjx_data)(start.data)
    full = jax.jit(lambda d: jax.lax.scan(jax.vmap(full_step), d, actions)[1])(full_data)
    lean = jax.jit(lambda s: jax.lax.scan(jax.vmap(lean_step), s, actions)[1])(start)
    assert np.abs(np.asarray(full)).max() > 0
    np.testing.assert_array_equal(np.asarray(lean), np.asarray(full))


# Each env's other physics settings (docs/environments.md): the GPU's (``gpu_physics``, here on
# MJX's JAX path) and every named collision-pair set besides the default. Slow: the same classes.
PHYSICS_VARIANTS = {
    "antmaze_4way": [envs.PhysicsOptions(contacts="torso_walls")],
    "dclaw_pose": [envs.PhysicsOptions(impl="jax", substeps=5, integrator="implicitfast")],
    "dclaw_turn": [envs.PhysicsOptions(contacts="robel_friction")],
    "dclaw_turn_robel_start": [envs.PhysicsOptions(contacts="robel_friction")],
}


def test_the_physics_variants_cover_every_env_setting():
    for name in SIZES:
        env = envs.make(name)
        wanted = [envs.PhysicsOptions(contacts=c) for c in env.contacts[1:]]
        if env.gpu_physics is not None and env.gpu_physics.impl != "warp":
            wanted.append(envs.PhysicsOptions(**{**vars(env.gpu_physics), "impl": "jax"}))
        assert sorted(map(repr, wanted)) == sorted(map(repr, PHYSICS_VARIANTS.get(name, []))), name


@pytest.mark.slow
@pytest.mark.parametrize(
    "name, options", [(n, o) for n, variants in PHYSICS_VARIANTS.items() for o in variants], ids=repr
)
def test_the_contract_under_other_physics(name, options):
    check_contract(envs.make(name, options), name, SIZES[name])
