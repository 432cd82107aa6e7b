"""The trainer's programs: retracing, seed independence, the chunk runner against the plain step, the
compute dtypes, and older configs."""

import chex
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from arl_jax import config as config_lib
from arl_jax.algorithm import chunk as chunk_lib
from arl_jax.algorithm.trainer import Trainer


@pytest.fixture(scope="module")
def tiny_cfg():
    return config_lib.load("tiny")


@pytest.mark.heavy  # a run compiled and resumed (about 40 s on two cores): run after the default suite
def test_chunk_compiles_once(tiny_cfg):
    trainer = Trainer(tiny_cfg)

    @jax.jit
    @chex.assert_max_traces(n=1)
    def chunk(state):
        return jax.vmap(trainer.chunk)(state)

    state = jax.jit(jax.vmap(trainer.init))(trainer.seed_keys())
    for _ in range(3):
        state, metrics = chunk(state)
    assert chunk._cache_size() == 1
    assert int(state.counters.env_steps[0]) == 3 * tiny_cfg.speed.chunk_steps
    assert np.isfinite(np.asarray(metrics["forward/critic_loss"])).any(axis=1).all()  # updates ran


def test_first_seed_trains_a_later_seed_of_a_run_with_its_keys():
    pair = Trainer(config_lib.load("tiny", ["seeds=2"]))
    second = Trainer(config_lib.load("tiny", ["seeds=1", "first_seed=1"]))
    np.testing.assert_array_equal(second.seed_keys()[0], pair.seed_keys()[1])
    assert second.seed_indices() == [1] and pair.seed_indices() == [0, 1]
    with pytest.raises(config_lib.ConfigError, match="first_seed must be >= 0"):
        config_lib.load("tiny", ["first_seed=-1"])


@pytest.mark.slow  # a seed in a larger program is also checked by test_method_sweep.py, by default
def test_a_seed_alone_equals_the_same_seed_in_a_batch_of_ten(tiny_cfg):
    many = Trainer(config_lib.load("tiny", ["seeds=10"]))
    one = Trainer(config_lib.load("tiny", ["seeds=1"]))
    np.testing.assert_array_equal(one.seed_keys()[0], many.seed_keys()[0])
    index = 3
    init = jax.jit(jax.vmap(many.init))
    chunk = jax.jit(jax.vmap(many.chunk))
    batch_state, _ = chunk(init(many.seed_keys()))
    alone_state, _ = chunk(init(many.seed_keys()[index : index + 1]))
    batch_leaves = jax.tree.leaves(batch_state)
    alone_leaves = jax.tree.leaves(alone_state)
    for b, a in zip(batch_leaves, alone_leaves, strict=True):
        np.testing.assert_allclose(np.asarray(b[index]), np.asarray(a[0]), rtol=1e-4, atol=1e-5)
    # And seeds differ from each other.
    assert not np.allclose(batch_state.env.obs[0], batch_state.env.obs[1])


def test_a_state_that_cannot_fit_is_refused_naming_what_does_not_fit(monkeypatch):
    from arl_jax.run import host

    monkeypatch.setattr(host, "available_memory", lambda device: 16 * 2**30)
    device = jax.devices()[0]
    # Buffers: 100 seeds x 2 x 5M transitions; the networks fit, so a smaller capacity would do.
    trainer = Trainer(config_lib.load(None, ["seeds=100", "steps=2000000000", "chunk_steps=1000"]))
    assert trainer.derived.buffer_capacity == 5_000_000
    with pytest.raises(config_lib.ConfigError, match=r"replay buffers need .*GiB.*buffer\.capacity=\d+$"):
        host.check_memory(trainer, device)
    # Networks: too wide to fit whatever the buffers; the check counts them from the state's shapes.
    wide = Trainer(config_lib.load("tiny", ["forward.hidden_sizes=200000,200000"]))
    with pytest.raises(config_lib.ConfigError, match="networks, their targets and optimiser states need"):
        host.check_memory(wide, device)
    # Room for less than one trial's transitions beside the networks: no impossible capacity suggested.
    tiny = Trainer(config_lib.load("tiny"))
    rest = tiny.state_bytes() - tiny.buffer_bytes()
    room = rest + tiny.buffer_bytes() * 0.5 * tiny.derived.forward_steps / tiny.derived.buffer_capacity
    monkeypatch.setattr(host, "available_memory", lambda device: room / 0.8)
    with pytest.raises(config_lib.ConfigError, match="use fewer seeds$"):
        host.check_memory(tiny, device)
    monkeypatch.setattr(host, "available_memory", lambda device: 16 * 2**30)
    host.check_memory(Trainer(config_lib.load("tiny")), device)  # what fits passes


def plain_steps(trainer: Trainer, state, steps: int):
    """``steps`` of the plain step (:meth:`step.Algorithm.step`: both roles' states in their own
    places, both updated and the acting one's kept), looped on the host: the reference the chunk
    runner must equal. Metrics stacked ``[seeds, steps]`` as a chunk's."""
    step = jax.jit(jax.vmap(trainer.step))
    rows = []
    for _ in range(steps):
        state, metrics = step(state)
        rows.append(metrics)
    return state, {k: jnp.stack([r[k].astype(jnp.float32) for r in rows], axis=1) for k in rows[0]}


@pytest.mark.heavy  # the slowest of the default checks: the README's test command runs it after the rest
def test_the_chunk_runner_equals_the_plain_step_looped():
    # A band the untrained C (about 0.5) misses: the reset role acts too within these 100 steps.
    # A short warm-up, so that both roles' buffers fill a batch and both roles learn. The chunk also
    # unrolls its loop (scan_unroll, a speed option: the same steps), so one compile checks both.
    band = ["curriculum.lambda1=0.8", "curriculum.lambda2=0.9", "warmup_steps=10"]
    slotted = Trainer(config_lib.load("tiny", [*band, "scan_unroll=2"]))
    assert chunk_lib.uses_role_slots(slotted.cfg)
    init = slotted.init_all()
    # Role slots: the acting role's state updated where it lies, the slots traded when the role
    # changes (some seeds change roles within these 100 steps, others never do). XLA fuses
    # differently in the two programs, which moves the last float bits: close, not equal.
    a, metrics_a = jax.jit(jax.vmap(slotted.chunk))(init)
    b, metrics_b = plain_steps(slotted, init, slotted.cfg.speed.chunk_steps)
    assert int(a.counters.env_steps[0]) == 100 and float(jnp.mean(a.counters.reset_steps)) > 0
    # Every learner took steps, so their parameters say whether each update is the plain one.
    assert float(jnp.mean(a.counters.trials)) > 0
    chex.assert_trees_all_equal(a.counters, b.counters)
    chex.assert_trees_all_close(a, b, rtol=1e-4, atol=1e-5)
    chex.assert_trees_all_close(metrics_a, metrics_b, rtol=1e-4, atol=1e-5)
    moved = jax.tree.map(lambda x, y: float(jnp.max(jnp.abs(x - y))), a.disc.params, init.disc.params)
    assert max(jax.tree.leaves(moved)) > 1e-4
    for role in ("forward", "reset"):
        moved = jax.tree.map(
            lambda x, y: float(jnp.max(jnp.abs(x - y))),
            getattr(a, role).actor_params,
            getattr(init, role).actor_params,
        )
        assert max(jax.tree.leaves(moved)) > 1e-4, role
    # Different sizes per role: the chunk carries both in their places and updates both.
    assert not chunk_lib.uses_role_slots(config_lib.load("tiny", ["reset.hidden_sizes=8,8"]))


def test_auto_compute_dtype_is_bfloat16_on_a_gpu_only_and_a_run_records_the_one_it_used():
    assert config_lib.concrete_dtype("auto", "gpu") == "bfloat16"
    assert config_lib.concrete_dtype("auto", "cpu") == "float32"
    assert config_lib.concrete_dtype("auto", "tpu") == "float32"
    assert config_lib.concrete_dtype("float32", "gpu") == "float32"
    pinned = config_lib.with_concrete_dtype(config_lib.load("tiny"), "gpu")
    assert config_lib.to_dict(pinned)["speed"]["compute_dtype"] == "bfloat16"


def test_moment_dtype_is_checked_and_reaches_every_adam_first_moment():
    with pytest.raises(config_lib.ConfigError, match="moment_dtype must be one of float32, bfloat16"):
        config_lib.load("tiny", ["speed.moment_dtype=float16"])
    state = Trainer(config_lib.load("tiny", ["speed.moment_dtype=bfloat16"], seeds=1)).init_all()
    adams = [state.forward.actor_opt_state, state.reset.critic_opt_state, state.rnd.opt_state]
    first_moments = [
        leaf
        for path, leaf in jax.tree_util.tree_leaves_with_path(adams)
        if any(getattr(entry, "name", None) == "mu" for entry in path)
    ]
    assert first_moments and {x.dtype for x in first_moments} == {jnp.dtype(jnp.bfloat16)}


@pytest.mark.slow  # about 60 s on two cores
def test_bfloat16_compute_keeps_the_state_in_float32():
    with pytest.raises(config_lib.ConfigError, match="compute_dtype must be one of auto, float32, bfloat16"):
        config_lib.load("tiny", ["speed.compute_dtype=float16"])
    full = Trainer(config_lib.load("tiny", ["warmup_steps=20", "speed.compute_dtype=float32"]))
    half = Trainer(config_lib.load("tiny", ["warmup_steps=20", "speed.compute_dtype=bfloat16"]))
    init = full.init_all()
    a, _ = jax.jit(jax.vmap(full.chunk))(init)
    b, _ = jax.jit(jax.vmap(half.chunk))(init)
    # Same state layout (checkpoints interchange), all float32 and finite.
    assert jax.tree.structure(a) == jax.tree.structure(b)
    for x in jax.tree.leaves((b.forward, b.reset, b.rnd, b.disc)):
        if jnp.issubdtype(x.dtype, jnp.floating):
            assert x.dtype == jnp.float32 and bool(jnp.all(jnp.isfinite(x)))
    # And the option really changes the arithmetic.
    diff = jax.tree.map(lambda x, y: jnp.max(jnp.abs(x - y)), a.forward.actor_params, b.forward.actor_params)
    assert max(float(d) for d in jax.tree.leaves(diff)) > 1e-6


def test_an_older_runs_config_with_retired_keys_still_loads(tmp_path):
    import json

    from arl_jax.run.saved import saved_run

    meta = {
        "config": {
            **config_lib.to_dict(config_lib.Config()),
            "stack_learners": True,
            "stack_roles": True,
            "speed": {
                **config_lib.to_dict(config_lib.Config())["speed"],
                "stack_roles": True,
                "role_slots": False,
            },
        },
        "env": {"layout": 1},
    }
    meta["derived"] = {"buffer_capacity": 1_000_000}
    (tmp_path / "config.json").write_text(json.dumps(meta))
    assert saved_run(tmp_path)[0] == config_lib.Config()


def test_a_turn_run_saved_before_the_turn_took_the_papers_start_reads_as_robels_start(tmp_path):
    import json

    from arl_jax.run import compat
    from arl_jax.run.saved import saved_run

    def saved_env(env, fmt):
        config = {**config_lib.to_dict(config_lib.Config()), "env": env}
        meta = {"format": fmt, "config": config, "derived": {"buffer_capacity": 1_000_000}}
        (tmp_path / "config.json").write_text(json.dumps(meta))
        return saved_run(tmp_path)[0].env

    assert saved_env("dclaw_turn", 2) == "dclaw_turn_robel_start"  # the valve at 0 until 2026-12-25
    assert saved_env("dclaw_turn_any_start", 2) == "dclaw_turn"
    assert saved_env("dclaw_turn", compat.FORMAT) == "dclaw_turn"
    assert saved_env("dclaw_pose", 2) == "dclaw_pose"


@pytest.mark.slow  # two compiles of a four-seed program, about 80 s on two cores
def test_role_slots_equal_the_plain_step_where_seeds_change_roles_apart():
    # LNT beside ours: LNT's rule reads the reset critic in every phase, and its seeds abort
    # trials at their own steps, so the seeds' roles change apart.
    args = ["curriculum.lambda1=0.8", "curriculum.lambda2=0.9", "sweep_method=ours,lnt"]
    slotted = Trainer(config_lib.load("tiny", args))
    init = slotted.init_all()
    a, metrics_a = plain_steps(slotted, init, slotted.cfg.speed.chunk_steps)
    b, metrics_b = jax.jit(jax.vmap(slotted.chunk))(init)
    assert len(set(a.counters.reset_steps.tolist())) > 1
    chex.assert_trees_all_equal(a.counters, b.counters)
    chex.assert_trees_all_close(a, b, rtol=1e-4, atol=1e-5)
    chex.assert_trees_all_close(metrics_a, metrics_b, rtol=1e-4, atol=1e-5)
