"""Where the full training step's time goes: each part timed alone, the same way as the whole.

Each part runs ``--chunk`` times in a ``lax.scan``, vmapped over ``--seeds``, jitted once and
timed after a warm-up call, so its milliseconds per step compare directly with the full step's
(``throughput.py``). The parts: one SAC update (the acting role's), the discriminator and RND
updates, the env step, sampling two batches and writing both buffers. What is left of the full
step beyond their sum is the phase logic, the actions, the role slots' trade and fusion effects.
Then the role slots around the SAC update as the trainer lays them out
(``sac_update_swap_when_switched``, :class:`RoleSlots`: acting and idle slots swapped only on the
steps where some seed's role changed, a loop that, vmapped, runs once or not at all over the whole
batch, so that the other steps copy nothing; the layouts it was chosen over:
benchmarks/RESULTS.md). How often a role changes is set by ``--switch-every``: the default, 470
steps, is half a cycle of ours on maze2d_1way at the paper's settings (500-step trials, reset
phases of 440 steps a trial on average after 200k steps, results/h200_2026-12-21_table2/t2_1way).
And a layout not built, timed the same way (``rnd_or_disc_update_swap_when_switched``): RND's
predictor and C in one padded slot, one of the two updates a seed a step; against the sum of
``rnd_update`` and ``disc_update`` it bounds what that layout could save.

    python benchmarks/breakdown.py --env maze2d_1way --seeds 10

With ``--cost``, each part is compiled for one step and XLA's cost analysis of it (FLOPs and bytes
accessed) is printed instead of a time: the step's proxies by part, with no device needed (on a
CPU, the CPU backend's analysis; ``--set speed.compute_dtype=bfloat16`` compiles a GPU's dtype).
"""

from __future__ import annotations

import argparse
import json
import sys

import jax
import jax.numpy as jnp
import optax
from throughput import donated_cost  # beside this script

from arl_jax import config as config_lib
from arl_jax.algorithm import buffer as buffer_lib
from arl_jax.algorithm import chunk as chunk_lib
from arl_jax.algorithm.chunk import RoleSlots
from arl_jax.algorithm.trainer import Trainer
from arl_jax.learners.networks import MLP
from arl_jax.learners.sac import Transition
from arl_jax.run.host import compile_and_time, median, versions


def _time(fn, carry, chunk: int, repeats: int) -> dict:
    """Median ms per step of ``fn`` (carry -> carry) scanned ``chunk`` times."""

    def scanned(c):
        return (jax.lax.scan(lambda c, _: (fn(c), None), c, None, length=chunk)[0],)

    _, compile_s, times, _ = compile_and_time(jax.jit(scanned, donate_argnums=0), (carry,), repeats)
    return {"compile_s": compile_s, "step_ms": 1e3 * median(times) / chunk}


SWITCH_EVERY = 470  # mean steps between a seed's role changes: see the module's docstring


def random_batch(trainer: Trainer, key) -> Transition:
    """A batch of the trainer's sizes from ``key``: what the timed updates learn on."""
    b, env = trainer.cfg.batch_size, trainer.env
    obs = jax.random.normal(key, (b, env.observation_size))
    action = jnp.tanh(obs[:, :1]) * jnp.ones((b, env.action_size))
    return Transition(obs, action, jnp.zeros(b), obs, jnp.zeros(b))


def next_role(was_forward, key, switch_every: int):
    """A seed's role after one step: changed with probability ``1 / switch_every``."""
    return was_forward ^ jax.random.bernoulli(key, 1.0 / switch_every)


def parts(trainer: Trainer, state, switch_every: int = SWITCH_EVERY) -> tuple[dict, dict]:
    """Two dicts name -> (function of the seeds' batched carry -> carry, one seed's carry, which the
    caller broadcasts over the seeds): layouts of the role choice compared with the SAC update
    alone, and the parts of the step. A seed's role changes with probability ``1 / switch_every``
    a step."""
    cfg, env = trainer.cfg, trainer.env
    b = cfg.batch_size

    def batch_of(key):
        return random_batch(trainer, key)

    def sac(c):
        s, key = c
        k_batch, k_update, key = jax.random.split(key, 3)
        return trainer.forward_sac.update(s, batch_of(k_batch), k_update)[0], key

    def disc(c):
        s, key = c
        k_batch, key = jax.random.split(key)
        x = batch_of(k_batch)
        return trainer.disc.update(s, x.obs, x.action, x.reward, jnp.ones(b))[0], key

    def rnd(c):
        s, key = c
        k_batch, key = jax.random.split(key)
        return trainer.rnd.update(s, batch_of(k_batch).next_obs)[0], key

    def env_step(c):
        s, key = c
        k_act, key = jax.random.split(key)
        return env.step(s, jax.random.uniform(k_act, (env.action_size,), minval=-1.0, maxval=1.0)), key

    def sample(c):
        bufs, acc, key = c
        k1, k2, key = jax.random.split(key, 3)
        x, _ = buffer_lib.sample(bufs[0], k1, b)
        y, _ = buffer_lib.sample(bufs[1], k2, b)
        return bufs, acc + jnp.sum(x.obs) + jnp.sum(y.next_obs), key

    def write(c):
        bufs, key = c
        k_obs, key = jax.random.split(key)
        obs = jax.random.normal(k_obs, (env.observation_size,))
        tr = Transition(obs, jnp.zeros(env.action_size), jnp.float32(0), obs, jnp.float32(0))
        return tuple(buffer_lib.add(x, tr, jnp.int32(0), jnp.bool_(True)) for x in bufs), key

    key = state.key
    v = jax.vmap
    alternatives = {
        # The trainer's layout: acting and idle slots, swapped only on the steps where some seed's
        # role changed (the three it was chosen over on the card: benchmarks/RESULTS.md, session 25).
        "sac_update_swap_when_switched": (
            swap_when_switched(trainer, switch_every),
            (RoleSlots(state.forward, state.reset, jnp.bool_(True)), key),
        ),
        # A layout not built: RND's predictor and C in one padded network and slot, so that each
        # seed computes one of the two updates a step. Its time against rnd_update + disc_update is
        # the most that layout could save.
        "rnd_or_disc_update_swap_when_switched": rnd_or_disc_slot(trainer, state, switch_every),
    }
    return alternatives, {
        "sac_update": (v(sac), (state.forward, key)),
        "disc_update": (v(disc), (state.disc, key)),
        "rnd_update": (v(rnd), (state.rnd, key)),
        "env_step": (v(env_step), (state.env, key)),
        "sample_2_batches": (v(sample), ((state.forward_buffer, state.reset_buffer), jnp.float32(0), key)),
        "write_2_buffers": (v(write), ((state.forward_buffer, state.reset_buffer), key)),
        # The step as a chunk's loop runs it (its carry in role slots): a chunk of one step would trade
        # the slots in and out on every step.
        "full_step": (
            v(lambda c: chunk_lib.step(trainer, c)[0]),
            chunk_lib.carry_of(state, chunk_lib.uses_role_slots(trainer.cfg)),
        ),
    }


def swap_when_switched(trainer: Trainer, switch_every: int):
    """The trainer's role slots (:class:`RoleSlots`): every seed's acting and
    idle SAC states traded only on the steps where some seed's role changed, then the acting one
    updated. A function of the seeds' batched carry (slots, key). Each seed draws from its own
    stream (the key folded with its index), so that seeds change roles apart even where the caller
    gave them one key."""

    def one_seed(slots: RoleSlots, key):
        k_role, k_batch, k_update = jax.random.split(key, 3)
        slots = slots.acting_as(next_role(slots.acting_is_forward, k_role, switch_every))
        new, _ = trainer.forward_sac.update(slots.acting, random_batch(trainer, k_batch), k_update)
        return slots.replace(acting=new)

    def step(c):
        slots, key = c
        own = jax.vmap(jax.random.fold_in)(key, jnp.arange(key.shape[0]))
        keys = jax.vmap(jax.random.split)(own)
        return jax.vmap(one_seed)(slots, keys[:, 0]), keys[:, 1]

    return step


def rnd_or_disc_slot(trainer: Trainer, state, switch_every: int):
    """RND's predictor and the discriminator as one network padded to both shapes (input: the
    observation and the action, zeros for RND; output: RND's embedding, C reading its first unit),
    Adam for both, in :class:`RoleSlots` traded as the SAC slots are, and one update a seed a step:
    of RND (against its fixed target) or of C, by the seed's phase. (function, one seed's carry)."""
    cfg, env = trainer.cfg, trainer.env
    net = MLP(cfg.rnd.hidden_sizes, cfg.rnd.embedding_size, trainer.rnd.target.dtype)
    optimizer = optax.adam(cfg.rnd.learning_rate)
    params = net.init(jax.random.PRNGKey(0), jnp.zeros((1, env.observation_size + env.action_size)))
    learner = (params, optimizer.init(params))

    def one_seed(slots: RoleSlots, target_params, key):
        k_role, k_batch, key = jax.random.split(key, 3)
        slots = slots.acting_as(next_role(slots.acting_is_forward, k_role, switch_every))
        is_disc, x = slots.acting_is_forward, random_batch(trainer, k_batch)
        target = trainer.rnd.target.apply(target_params, x.obs)
        inputs = jnp.concatenate([x.obs, jnp.where(is_disc, x.action, 0.0)], axis=-1)

        def loss_fn(p):
            out = net.apply(p, inputs)
            novelty = jnp.mean(jnp.sum((out - target) ** 2, axis=-1))
            success = jnp.mean(optax.sigmoid_binary_cross_entropy(out[:, 0], x.reward > 0))
            return jnp.where(is_disc, success, novelty)

        p, o = slots.acting
        grads = jax.grad(loss_fn)(p)
        updates, o = optimizer.update(grads, o)
        return slots.replace(acting=(optax.apply_updates(p, updates), o))

    def step(c):
        slots, target_params, key = c
        own = jax.vmap(jax.random.fold_in)(key, jnp.arange(key.shape[0]))
        keys = jax.vmap(jax.random.split)(own)
        return jax.vmap(one_seed)(slots, target_params, keys[:, 0]), target_params, keys[:, 1]

    return step, (RoleSlots(learner, learner, jnp.bool_(True)), state.rnd.target_params, state.key)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--env", default="maze2d_1way")
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--chunk", type=int, default=200)
    p.add_argument("--repeats", type=int, default=3)
    p.add_argument("--capacity", type=int, default=100_000, help="buffer capacity per seed and role")
    p.add_argument("--config", help="config file or name in configs/ (default: the paper's sizes)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    p.add_argument(
        "--switch-every", type=int, default=SWITCH_EVERY, help="mean steps between a seed's role changes"
    )
    p.add_argument(
        "--cost", action="store_true", help="print each part's FLOPs and bytes (one step), not its time"
    )
    args = p.parse_args(argv)
    if args.switch_every < 1:
        p.error(f"--switch-every must be at least 1, got {args.switch_every}")
    cfg = config_lib.load(
        args.config,
        args.set,
        env=args.env,
        seeds=args.seeds,
        speed={"chunk_steps": args.chunk},
        steps=max(args.capacity, args.chunk),
        warmup_steps=0,
        buffer={"capacity": args.capacity},
    )
    trainer = Trainer(cfg)
    device = jax.devices()[0]
    # Buffers half full so sampling reads spread-out rows, as in a run.
    state = trainer.init_all()
    half = args.capacity // 2
    state = state.replace(
        forward_buffer=state.forward_buffer.replace(size=jnp.full_like(state.forward_buffer.size, half)),
        reset_buffer=state.reset_buffer.replace(size=jnp.full_like(state.reset_buffer.size, half)),
    )
    rows, alt_rows = [], []
    alternatives, step_parts = parts(trainer, jax.tree.map(lambda x: x[0], state), args.switch_every)
    for name, (fn, carry) in [*step_parts.items(), *alternatives.items()]:
        batched = jax.tree.map(lambda x: jnp.broadcast_to(x, (args.seeds, *jnp.shape(x))).copy(), carry)
        result = donated_cost(fn, batched) if args.cost else _time(fn, batched, args.chunk, args.repeats)
        row = {
            "benchmark": "step_breakdown_cost" if args.cost else "step_breakdown",
            "part": name,
            "env": args.env,
            "seeds": args.seeds,
            "device": device.device_kind,
            "chunk_steps": args.chunk,
            "buffer_capacity": args.capacity,
            "command": " ".join(["python", *sys.argv]),
            "compute_dtype": config_lib.concrete_dtype(cfg.speed.compute_dtype, jax.default_backend()),
            "versions": versions(),
            **result,
        }
        (alt_rows if name in alternatives else rows).append(row)
        print(json.dumps(row), flush=True)
    if args.cost:
        print_costs(rows, alt_rows, f"{device.device_kind} backend's analysis, {args.seeds} seeds")
        return 0
    full = rows[-1]["step_ms"]
    print(f"\n{'part':>18} {'ms/step':>9} {'of full':>8}   ({device.device_kind}, {args.seeds} seeds)")
    for r in rows:
        print(f"{r['part']:>18} {r['step_ms']:>9.3f} {100 * r['step_ms'] / full:>7.0f}%")
    rest = full - sum(r["step_ms"] for r in rows[:-1])
    print(f"{'rest (logic, fusion)':>18} {rest:>9.3f} {100 * rest / full:>7.0f}%")
    by_part = {r["part"]: r["step_ms"] for r in rows + alt_rows}
    print("\nthe acting role's SAC update with its role choice, against the update alone:")
    alone = by_part["sac_update"]
    print(
        f"{'sac_update_swap_when_switched':>38} {by_part['sac_update_swap_when_switched']:>9.3f} ms  "
        f"({by_part['sac_update_swap_when_switched'] - alone:+.3f} ms)"
    )
    both = by_part["rnd_update"] + by_part["disc_update"]
    print("RND or C in one padded slot, against rnd_update + disc_update:")
    print(
        f"{'rnd_or_disc_update_swap_when_switched':>38} "
        f"{by_part['rnd_or_disc_update_swap_when_switched']:>9.3f} ms  "
        f"({by_part['rnd_or_disc_update_swap_when_switched'] - both:+.3f} ms)"
    )
    return 0


def print_costs(rows: list[dict], alt_rows: list[dict], where: str) -> None:
    gb, mb = (lambda r: r["flops_per_step"] / 1e9), (lambda r: r["bytes_per_step"] / 1e6)
    full = rows[-1]
    print(f"\n{'part':>18} {'GFLOP':>8} {'MB':>8} {'of full':>8}   ({where}, one step)")
    for r in rows:
        print(f"{r['part']:>18} {gb(r):>8.2f} {mb(r):>8,.0f} {100 * mb(r) / mb(full):>7.0f}%")
    print(f"{'rest (logic, fusion)':>18} {'':>8} {mb(full) - sum(mb(r) for r in rows[:-1]):>8,.0f}")
    print("\nthe layouts not in the step (the SAC slots against sac_update; RND or C against both):")
    for r in alt_rows:
        print(f"{r['part']:>38} {mb(r):>8,.0f} MB")


if __name__ == "__main__":
    raise SystemExit(main())
