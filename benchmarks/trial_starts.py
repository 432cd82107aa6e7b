"""Where a run's reset policies hand trials over, and how its forward policies fare from there.

For each seed of a run's checkpoint: its reset policy, sampled as in training, runs ``T_reset``
steps from the task's initial state (what R3L does after every manual reset; ours hands over
earlier where C is in its band); its forward policy, sampled as in training, then runs a trial of
``T_forward`` steps from those hand-over states, from uniform valid states (OracleRL's starts) and
from the initial state. Per start kind it prints one JSON row per seed and a table: the start's
goal distance and joint speed (the norm of qvel), whether the trial ends in the goal (its label),
whether it passes through the goal, and its closest approach.

    python benchmarks/trial_starts.py RUN_DIR [--trials 256] [--seed 0] [--out DIR]

With ``--out``, ``DIR/metrics.jsonl`` holds one row per seed (``step``, ``seed``, ``method``, and a
``START/FIGURE`` column each), which ``benchmarks/check_results.py`` reads as a run's rows.

``--forward-method M`` runs the forward policies of method M's seeds instead (of the same run, or
of ``--forward-from OTHER_RUN``; the k-th seed's hand-overs go to M's k-th seed, cycling), so
that the same hand-over states can be tried with a forward policy that has learned the task.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from arl_jax.evaluate import _load


def reset_phase(trainer, reset_params, starts, key, steps: int):
    """``steps`` of the reset policy, sampled, from each of ``starts``: the states it ends at."""
    env, sac = trainer.env, trainer.reset_sac

    def body(state, k):
        action = sac.sample_action(reset_params, state.obs, k)
        return jax.vmap(env.step)(state, action), None

    return jax.lax.scan(body, starts, jax.random.split(key, steps))[0]


def trial(trainer, forward_params, starts, key, steps: int) -> dict:
    """A forward trial of ``steps`` sampled actions from each of ``starts``: its label, whether it
    passed through the goal, its closest approach, and its start's distance and joint speed."""
    env, sac = trainer.env, trainer.forward_sac

    def body(carry, k):
        state, closest, passed = carry
        state = jax.vmap(env.step)(state, sac.sample_action(forward_params, state.obs, k))
        distance = jax.vmap(env.goal_distance)(state)
        return (state, jnp.minimum(closest, distance), passed | jax.vmap(env.success)(state)), None

    start_distance = jax.vmap(env.goal_distance)(starts)
    carry = (starts, start_distance, jax.vmap(env.success)(starts))
    last, closest, passed = jax.lax.scan(body, carry, jax.random.split(key, steps))[0]
    return {
        "start_distance": start_distance,
        "start_speed": jnp.linalg.norm(starts.data.qvel, axis=-1),
        "won": jax.vmap(env.success)(last).astype(jnp.float32),
        "passed_through_goal": passed.astype(jnp.float32),
        "closest": closest,
    }


STARTS = ("handed_over", "uniform_valid", "initial")
FIGURES = ("start_distance", "start_speed", "won", "passed_through_goal", "closest")


def write_rows(folder: Path, rows: list[dict]) -> None:
    """``folder/metrics.jsonl``: one row per seed, a ``START/FIGURE`` column for each start kind."""
    by_seed: dict[int, dict] = {}
    for r in rows:
        row = by_seed.setdefault(
            r["seed_index"],
            {k: r[k] for k in ("step", "method", "forward_method", "forward_seed_index", "trials")}
            | {"seed": r["seed_index"], "run": r["run"], "forward_from": r["forward_from"]},
        )
        row.update({f"{r['start']}/{k}": r[k] for k in FIGURES})
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.jsonl").write_text("".join(json.dumps(row) + "\n" for row in by_seed.values()))


def method_names(trainer, state) -> list[str]:
    """Each seed's method."""
    return [trainer.methods.rules[m].name for m in np.asarray(state.curriculum.method)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("run", type=Path, help="a run directory (its newest checkpoint) or a checkpoint's folder")
    p.add_argument("--forward-method", help="the method whose seeds' forward policies run the trials")
    p.add_argument("--forward-from", type=Path, help="the run that --forward-method's seeds are in")
    p.add_argument("--trials", type=int, default=256, help="trials per seed and start kind")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", type=Path, help="a folder for metrics.jsonl: one row per seed")
    args = p.parse_args(argv)
    if args.trials < 1:
        p.error(f"--trials must be at least 1, got {args.trials}")
    if args.forward_from is not None and args.forward_method is None:
        p.error("--forward-from names the run of --forward-method's seeds: give --forward-method too")
    trainer, state, step = _load(args.run, None)
    methods = method_names(trainer, state)
    other, forward_state = trainer, state
    if args.forward_from is not None:
        other, forward_state, _ = _load(args.forward_from, None)
        if other.env.name != trainer.env.name:
            p.error(f"--forward-from is a run of {other.env.name}, not of {trainer.env.name}")
    forward_methods = method_names(other, forward_state)
    if args.forward_method is not None and args.forward_method not in forward_methods:
        have = ", ".join(dict.fromkeys(forward_methods))
        p.error(f"--forward-method {args.forward_method}: that run's methods are {have}")
    forward_seeds = [j for j, m in enumerate(forward_methods) if m == args.forward_method]
    env, n = trainer.env, args.trials
    lengths = trainer.derived

    @jax.jit
    def one_seed(reset_params, forward_params, key):
        k_initial, k_valid, k_reset, *k_trials = jax.random.split(key, 6)
        initial = jax.vmap(env.sample_initial_state)(jax.random.split(k_initial, n))
        starts = dict(
            zip(
                STARTS,
                (
                    reset_phase(trainer, reset_params, initial, k_reset, lengths.reset_steps),
                    jax.vmap(env.sample_valid_state)(jax.random.split(k_valid, n)),
                    initial,
                ),
                strict=True,
            )
        )
        return {
            kind: trial(trainer, forward_params, s, k, lengths.forward_steps)
            for (kind, s), k in zip(starts.items(), k_trials, strict=True)
        }

    rows = []
    for i in range(trainer.n_seeds):
        kth = sum(m == methods[i] for m in methods[:i])  # this seed's place among its method's
        j = forward_seeds[kth % len(forward_seeds)] if forward_seeds else i
        pick = lambda tree, k: jax.tree.map(lambda x: x[k], tree)  # noqa: E731
        out = one_seed(
            pick(state.reset.actor_params, i),
            pick(forward_state.forward.actor_params, j),
            jax.random.PRNGKey(args.seed * 1000 + i),
        )
        for kind, values in out.items():
            row = {
                "run": str(args.run),
                "step": step,
                "seed_index": i,
                "method": methods[i],
                "start": kind,
                "forward_from": str(args.forward_from or args.run),
                "forward_seed_index": j,
                "forward_method": forward_methods[j],
                "trials": n,
                **{k: float(jnp.mean(v)) for k, v in values.items()},
            }
            rows.append(row)
            print(json.dumps(row), flush=True)
    if args.out is not None:
        write_rows(args.out, rows)
    heads = ("seed", "method", "forward", "start", "distance", "speed", "won", "passed", "closest")
    widths = (4, 10, 10, 14, 9, 7, 6, 7, 8)
    print("\n" + " ".join(f"{h:>{w}}" for h, w in zip(heads, widths, strict=True)))
    for r in rows:
        cells = (r["seed_index"], r["method"], r["forward_method"], r["start"])
        numbers = tuple(r[k] for k in FIGURES)
        print(
            " ".join(
                [
                    *(f"{c:>{w}}" for c, w in zip(cells, widths, strict=False)),
                    *(f"{x:>{w}.3f}" for x, w in zip(numbers, widths[4:], strict=True)),
                ]
            )
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
