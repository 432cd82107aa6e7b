"""Command line: AS and SR of a checkpoint's deterministic forward policy, its critic's bias, its
curriculum heatmap, a video and its discriminator's data by maze cell: ``python -m arl_jax.evaluate
RUN_DIR_OR_CHECKPOINT [--episodes N] [--seed-index i] [--heatmap F] [--video F.mp4] [--labels]``.
The rollouts themselves are :mod:`arl_jax.algorithm.rollout`'s, through the evaluation training logs
(:func:`arl_jax.algorithm.evaluation.evaluate`); the cell table is :mod:`arl_jax.labels`'s.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from arl_jax import config as config_lib
from arl_jax import labels
from arl_jax.algorithm import evaluation as evaluation_lib
from arl_jax.algorithm.trainer import Trainer, trainer_for
from arl_jax.run import checkpoint as checkpoint_lib
from arl_jax.run import saved
from arl_jax.run.arguments import ArgumentParser
from arl_jax.run.paths import unwritable_file
from arl_jax.run.run_dir import RunDirectory


def _load(target: Path, seed_index: int | None, buffers: bool = False):
    """The trainer and the agents' state of a run directory or one checkpoint step folder, and its step;
    the replay buffers too where ``buffers`` (CheckpointError if the checkpoint was saved without them)."""
    run_dir, step = target, None
    if (target / "_CHECKPOINT_METADATA").exists() or target.parent.name == "checkpoints":
        if not target.name.isdigit():
            raise checkpoint_lib.CheckpointError(
                f"{target} is not a checkpoint of a step (a folder set aside, or a partial save); "
                f"name {target.parent} or a step folder in it"
            )
        run_dir, step = target.parent.parent, int(target.name)
    if not (run_dir / "config.json").is_file():
        raise checkpoint_lib.CheckpointError(f"{target} is neither a run directory nor a checkpoint folder")
    RunDirectory(run_dir).note_if_running()
    _, cfg = saved.saved_run(run_dir)
    mngr = checkpoint_lib.manager(run_dir, keep=cfg.checkpoint.keep, read_only=True)
    if mngr.latest_step() is None or (step is not None and step not in mngr.all_steps()):
        raise checkpoint_lib.CheckpointError(
            f"{run_dir} has no complete checkpoint{'' if step is None else f' at step {step}'}"
        )
    trainer = trainer_for(cfg)
    if seed_index is not None and not 0 <= seed_index < trainer.n_seeds:
        raise checkpoint_lib.CheckpointError(
            f"--seed-index {seed_index} is out of range: the run has {trainer.n_seeds} seeds"
        )
    if buffers:  # for the cell table, which only a maze has: refused before any buffer is read
        try:
            labels.require_maze(trainer)
        except ValueError as e:
            raise checkpoint_lib.CheckpointError(str(e)) from None
    template = jax.eval_shape(trainer.init_all)
    if step is None:  # the newest intact one; a named step is that step or an error
        skip = lambda message: print(f"skipped: {message}", file=sys.stderr)  # noqa: E731
        step, state, meta = checkpoint_lib.restore_newest_intact(mngr, template, buffers, skip)
    else:
        meta = checkpoint_lib.read_meta(mngr, step) if buffers else {}
        state = checkpoint_lib.restore(mngr, step, template, include_buffers=buffers and meta["buffers"])
    if buffers and not meta["buffers"]:
        raise checkpoint_lib.CheckpointError(
            f"checkpoint step {step} in {run_dir} holds no replay buffers (saved with"
            " checkpoint.buffers=false), and --labels reads the forward buffer"
        )
    # Evaluation needs no buffers, so their unrestored placeholders are dropped; the other leaves
    # the restore returns as bare shapes (the physics state's fields of size zero) become zero arrays.
    if not buffers:
        state = state.replace(forward_buffer=None, reset_buffer=None)
    state = jax.tree.map(
        lambda x: jnp.zeros(x.shape, x.dtype) if isinstance(x, jax.ShapeDtypeStruct) else x, state
    )
    return trainer, state, step


def _parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="python -m arl_jax.evaluate",
        description="AS and SR of a checkpoint's deterministic forward policy.",
    )
    p.add_argument("target", type=Path, help="run directory (latest checkpoint) or checkpoints/<step> folder")
    p.add_argument(
        "--episodes",
        type=int,
        help="episodes per seed and start distribution (default 100; with --heatmap or --video the AS/SR "
        "table is made only when this is given)",
    )
    p.add_argument("--seed-index", type=int, help="evaluate only this seed of the program")
    p.add_argument("--heatmap", type=Path, help="PNG of C(s, a), a ~ pi_r, over the env's valid states")
    p.add_argument("--video", type=Path, help="MP4 of the deterministic forward policy (one seed)")
    p.add_argument("--video-episodes", type=int, default=3, help="episodes in the video, from uniform starts")
    p.add_argument(
        "--labels",
        action="store_true",
        help="per maze cell: the discriminator's labelled forward data there, their success share, the "
        "trials since one last reached the cell and C(s, a) on them, then C against the forward trials "
        "won from fresh starts in the cell (reads the checkpoint's buffers)",
    )
    p.add_argument("--key", type=int, default=0, help="random seed of the evaluation")
    return p


def main(argv: list[str] | None = None) -> int:
    """The command line (module docstring); 2 on a bad argument or an unreadable checkpoint."""
    p = _parser()
    args = p.parse_args(argv)
    import absl.logging

    absl.logging.set_verbosity("error")  # Orbax's notes on read-only managers
    if args.episodes is not None and not 1 <= args.episodes <= config_lib.MAX_EVAL_EPISODES:
        p.error(f"--episodes must lie in [1, {config_lib.MAX_EVAL_EPISODES:,}], got {args.episodes:,}")
    if args.video_episodes < 1:
        p.error("--video-episodes must be >= 1")
    if args.video and args.video.suffix.lower() != ".mp4":
        p.error("--video must name an .mp4 file")
    for path in (args.heatmap, args.video):
        if path is not None and (why := unwritable_file(path)):
            print(f"error: {why}", file=sys.stderr)
            return 2
    try:
        trainer, state, step = _load(args.target, args.seed_index, buffers=args.labels)
    except (checkpoint_lib.CheckpointError, config_lib.ConfigError) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    for path in (args.heatmap, args.video):
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
    seeds = range(trainer.n_seeds) if args.seed_index is None else [args.seed_index]
    pick = np.asarray(list(seeds))
    state = jax.tree.map(lambda x: x[pick], state)
    if args.labels:
        _print_labels(trainer, state, pick, step, args.key)
    if args.episodes is not None or not (args.heatmap or args.video or args.labels):
        _print_table(trainer, state, pick, step, args.episodes or 100, args.key)
    from envs.render import RenderError

    try:
        if args.heatmap:
            _heatmap(trainer, state, args.heatmap, step, pick)
            print(f"heatmap: {args.heatmap}")
        if args.video:
            n_frames = _video(
                trainer, jax.tree.map(lambda x: x[0], state), args.video, args.video_episodes, args.key
            )
    except RenderError as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    except OSError as e:  # the disk filled up, the folder went away
        print(f"error: cannot write {e.filename or 'the output'}: {e.strerror or e}", file=sys.stderr)
        return 2
    if args.video:
        print(f"video: {args.video} ({args.video_episodes} episodes of seed {pick[0]}, {n_frames} frames)")
    return 0


def _print_table(trainer: Trainer, state, pick, step: int, episodes: int, seed: int) -> None:
    """AS and SR per seed and as mean ± std, from uniform valid starts and the initial distribution,
    and the forward critic's Q at uniform starts with its bias against the Monte-Carlo return
    (a method column where the run trains several)."""
    keys = jax.random.split(jax.random.PRNGKey(seed), len(pick))
    result = jax.device_get(evaluation_lib.programs(trainer, None, episodes).evaluate(state, keys))
    valid = {m: result[f"eval/{m}"] for m in ("avg_steps", "success_rate")}
    initial = {m: result[f"eval_deployed/{m}"] for m in ("avg_steps", "success_rate")}
    q, bias = result["eval/forward_q"], result["eval/forward_q_bias"]
    methods = [trainer.seed_groups()[i].method for i in pick]
    several = len(trainer.methods.rules) > 1
    names = ",".join(r.name for r in trainer.methods.rules)
    print(f"{trainer.cfg.env} {names}, checkpoint step {step:,}, {episodes} episodes per seed")
    column = f" {'method':<10}" if several else ""
    print(
        f"{'seed':>5}{column} {'AS uniform':>15} {'SR uniform':>15} {'AS initial':>15} {'SR initial':>15}"
        f" {'forward Q':>15} {'Q bias':>15}"
    )
    for i, index in enumerate(pick):
        method = f" {methods[i]:<10}" if several else ""
        print(
            f"{index:>5}{method} {valid['avg_steps'][i]:>15.1f} {valid['success_rate'][i]:>15.2f} "
            f"{initial['avg_steps'][i]:>15.1f} {initial['success_rate'][i]:>15.2f} "
            f"{q[i]:>15.1f} {bias[i]:>+15.1f}"
        )

    def ms(x):
        return f"{np.mean(x):.2f} ± {np.std(x):.2f}"

    for name in dict.fromkeys(methods):
        rows = np.asarray([m == name for m in methods])
        label = f" {name:<10}" if several else ""
        print(
            f"{'mean':>5}{label} {ms(valid['avg_steps'][rows]):>15} {ms(valid['success_rate'][rows]):>15} "
            f"{ms(initial['avg_steps'][rows]):>15} {ms(initial['success_rate'][rows]):>15} "
            f"{ms(q[rows]):>15} {ms(bias[rows]):>15}"
        )


def _print_labels(trainer: Trainer, state, pick, step: int, seed: int) -> None:
    """Each seed's discriminator data by maze cell (:mod:`arl_jax.labels`)."""
    for i, index in enumerate(pick):
        one = jax.tree.map(lambda x, i=i: x[i], state)
        method = trainer.seed_groups()[index].method
        print(
            f"{trainer.cfg.env} seed {index} ({method}), checkpoint step {step:,}:"
            f" {int(one.counters.trials):,} trials, {int(one.counters.successes):,} won"
        )
        print(labels.format_table(labels.cell_table(trainer, one, seed=seed)))


def _video(trainer, state, path: Path, episodes: int, key: int, max_fps: float = 30.0) -> int:
    """Render ``episodes`` rollouts of one seed's deterministic forward policy from uniform valid
    starts, each until its first success (held for half a second) or the horizon."""
    from envs.render import render_frames, write_video

    env, sac = trainer.env, trainer.forward_sac
    horizon = env.max_episode_steps

    def episode(k):
        start = env.sample_valid_state(k)

        def step(s, _):
            nxt = env.step(s, sac.deterministic_action(state.forward.actor_params, s.obs))
            return nxt, (nxt.data.qpos, env.success(nxt))

        _, (qpos, success) = jax.lax.scan(step, start, None, length=horizon)
        return jnp.concatenate([start.data.qpos[None], qpos]), jnp.concatenate(
            [env.success(start)[None], success]
        )

    keys = jax.random.split(jax.random.fold_in(jax.random.PRNGKey(key), 1), episodes)
    qpos, success = jax.device_get(jax.jit(jax.vmap(episode))(keys))
    stride = max(1, int(round(1.0 / (env.dt * max_fps))))
    fps = 1.0 / (env.dt * stride)
    hold = int(0.5 * fps)
    clips = []
    for q, ok in zip(qpos, success, strict=True):
        end = int(np.argmax(ok)) + 1 if ok.any() else len(q)
        clip = q[:end:stride]
        clips.append(np.concatenate([clip, np.repeat(clip[-1:], hold, axis=0)]))
    frames = render_frames(env, np.concatenate(clips))
    write_video(path, frames, fps)
    return len(frames)


def _heatmap(trainer, state, path: Path, step: int, seeds: np.ndarray) -> None:
    """C(s, a), a ~ pi_r, over the probe grid: the mean over ``seeds`` (the state's), the goal and
    the initial state marked on a maze."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from arl_jax.report.figures import mark_maze

    probe, grid = trainer.env.probe_states()
    keys = jax.random.split(jax.random.PRNGKey(1), state.counters.env_steps.shape[0])
    probs = np.asarray(evaluation_lib.programs(trainer).score_grid(state, probe, keys)).mean(axis=0)
    field = np.full(grid["free"].shape, np.nan, np.float32)
    field[grid["free"]] = probs
    xs, ys = grid["x"], grid["y"]
    fig, ax = plt.subplots(figsize=(5.5, 4.5))
    image = ax.imshow(field, origin="lower", extent=(xs[0], xs[-1], ys[0], ys[-1]), vmin=0, vmax=1)
    fig.colorbar(image, label="success probability C(s, a)")
    if mark_maze(ax, grid):
        ax.legend(loc="upper left", fontsize=7, framealpha=0.6)
        ax.set_aspect("equal")
    ax.set_xlabel(str(grid.get("x_label", "x (m)")))
    ax.set_ylabel(str(grid.get("y_label", "y (m)")))
    listed = ", ".join(map(str, seeds)) if len(seeds) <= 4 else f"{seeds[0]}, ..., {seeds[-1]}"
    which = f"seed {seeds[0]}" if len(seeds) == 1 else f"mean over {len(seeds)} seeds ({listed})"
    ax.set_title(f"{trainer.cfg.env}: C(s, a), a ~ pi_r, step {step:,}\n{which}", fontsize=9)
    fig.savefig(path, dpi=110)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(main())
