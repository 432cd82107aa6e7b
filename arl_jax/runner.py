"""The host loop: compile once, run chunks, evaluate, log, show progress.

Nothing here runs inside the compiled step; it only moves small metric arrays
to the host between chunks.
"""

from __future__ import annotations

import dataclasses
import json
import math
import platform
import signal
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm

from arl_jax import __version__, metrics_file, sharding
from arl_jax import checkpoint as checkpoint_lib
from arl_jax.config import Config, ConfigError, to_dict
from arl_jax.curriculum import group_labels
from arl_jax.trainer import Trainer

EVAL_KEY_TAG = 0x5EED  # separates evaluation keys from training keys


def versions() -> dict[str, str]:
    import flax
    import mujoco
    import optax

    return {
        "arl_jax": __version__,
        "jax": jax.__version__,
        "mujoco": mujoco.__version__,
        "flax": flax.__version__,
        "optax": optax.__version__,
        "python": platform.python_version(),
    }


def available_memory(device: jax.Device) -> int | None:
    """Bytes a new allocation may take on ``device`` (None if unknown)."""
    if device.platform == "cpu":
        import psutil

        return psutil.virtual_memory().available
    stats = device.memory_stats() or {}
    if "bytes_limit" in stats:
        return stats["bytes_limit"] - stats.get("bytes_in_use", 0)
    return None


def check_memory(trainer: Trainer, device: jax.Device, n_devices: int = 1) -> None:
    """Fail before allocating when the buffers cannot fit (each of ``n_devices`` holds its share)."""
    need = trainer.buffer_bytes() / n_devices
    have = available_memory(device)
    if have is not None and need > 0.8 * have:
        per_slot = need * n_devices / (2 * trainer.n_seeds * trainer.derived.buffer_capacity)
        fits = int(0.8 * have * n_devices / (2 * trainer.n_seeds * per_slot))
        raise ConfigError(
            f"replay buffers need {need / 2**30:.1f} GiB per device ({trainer.n_seeds} seeds x 2 buffers x "
            f"{trainer.derived.buffer_capacity:,} transitions) but {device.platform} has "
            f"{have / 2**30:.1f} GiB free; use fewer seeds or --set buffer.capacity={fits:,}".replace(",", "")
        )


def reduce_chunk(metrics: dict) -> dict:
    """Per seed, the sum and count of non-NaN values over the chunk's steps."""
    return {
        k: (jnp.nansum(v, axis=-1), jnp.sum(~jnp.isnan(v), axis=-1).astype(jnp.float32))
        for k, v in metrics.items()
    }


class MetricLog:
    """Accumulates chunk metrics between log steps; writes metrics.jsonl rows."""

    def __init__(self, path: Path):
        self.path = path
        self.sums: dict[str, np.ndarray] = {}
        self.counts: dict[str, np.ndarray] = {}

    def add(self, reduced: dict) -> None:
        for k, (s, c) in sharding.to_host(reduced).items():
            self.sums[k] = self.sums.get(k, 0.0) + s
            self.counts[k] = self.counts.get(k, 0.0) + c

    def means(self, clear: bool = True) -> dict[str, np.ndarray]:
        with np.errstate(invalid="ignore", divide="ignore"):
            out = {k: self.sums[k] / self.counts[k] for k in self.sums}
        if clear:
            self.sums, self.counts = {}, {}
        return out

    def write(self, rows: list[dict]) -> None:
        metrics_file.append_rows(self.path, rows)


def _clean(value):
    value = float(value)
    return None if math.isnan(value) else value


class TensorBoard:
    """Scalar means over the seeds of each group (method and range), as TensorBoard event files in
    the run directory; tags are prefixed with the group's label where a program has several."""

    def __init__(self, run_dir: Path, labels: list[str]):
        from tensorboardX import SummaryWriter

        self.writer = SummaryWriter(str(run_dir))
        self.labels = labels

    def write(self, rows: list[dict], step: int) -> None:
        for index, label in enumerate(self.labels):
            group = [r for r in rows if r["group"] == index]
            prefix = f"{label}/" if len(self.labels) > 1 else ""
            for key in group[0]:
                values = [r[key] for r in group if isinstance(r.get(key), (int, float))]
                if values and key not in ("step", "seed", "group"):
                    self.writer.add_scalar(prefix + key, float(np.mean(values)), step)
        self.writer.flush()

    def close(self) -> None:
        self.writer.close()


class StopRequest:
    """Ctrl-C or SIGTERM asks the loop to stop after the chunk in flight; it says at once what will
    happen. A second Ctrl-C quits without saving, except while a checkpoint is written: that one
    finishes first (a half-written one helps nobody).

    A flag rather than an exception, so the state donated to the running chunk is never lost.
    """

    def __init__(self):
        self.requested = False
        self.saving = False
        self.chunk_seconds: float | None = None  # wall time of the last chunk
        self.last_saved = "none yet"  # the newest checkpoint, for the messages
        self.previous = {}

    def _handle(self, signum, frame):
        if self.saving:
            self.requested = True
            print("a checkpoint is being written; the run stops once it is complete", file=sys.stderr)
            return
        if self.requested and signum == signal.SIGINT:
            print(f"quitting now; the newest checkpoint is {self.last_saved}", file=sys.stderr)
            raise KeyboardInterrupt
        self.requested = True
        left = (
            "its first compile and run" if self.chunk_seconds is None else f"about {self.chunk_seconds:.0f} s"
        )
        print(
            f"stopping after the chunk in flight ({left}); then a checkpoint is saved and the step "
            "evaluated. Ctrl-C again quits at once",
            file=sys.stderr,
        )

    def __enter__(self):
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def wait_for(tree) -> None:
    """Block until ``tree``'s arrays are computed, in short sleeps, so that a signal handler runs at
    once instead of after the computation (a blocking transfer holds Python off meanwhile)."""
    leaves = [x for x in jax.tree.leaves(tree) if hasattr(x, "is_ready")]
    while not all(x.is_ready() for x in leaves):
        time.sleep(0.005)  # at most this much later than a blocking wait, per chunk


def _truncate_rows(path: Path, after_step: int) -> None:
    """Drop metric rows logged after ``after_step`` (written after the checkpoint a run resumes from)
    and the rows a stop wrote (the resumed run logs that interval in full at its next log step)."""
    if not path.exists():
        return
    lines, torn = metrics_file.read_lines(path)
    if torn:
        print(f"{path}: dropped a torn last line ({len(torn)} bytes, cut off mid-write)", file=sys.stderr)
    kept = [
        line for line in lines if (row := json.loads(line))["step"] <= after_step and not row.get("stopped")
    ]
    path.write_text("".join(line + "\n" for line in kept))


CHUNK_TARGET_S = 3.0  # wall time a shortened chunk aims at


def step_seconds_estimate(trainer: Trainer) -> float:
    """Seconds one step of all seeds takes on a CPU, estimated without compiling it: the step's
    FLOPs (XLA's count of the lowered program) at 30% of a measured matmul rate (about what the
    paper-size step achieves on two cores)."""
    shapes = jax.eval_shape(trainer.init_all)
    flops = jax.jit(jax.vmap(trainer.step)).lower(shapes).cost_analysis().get("flops", 0.0)
    x = jnp.ones((512, 512), jnp.float32)
    matmul = jax.jit(lambda a: a @ a)
    matmul(x).block_until_ready()
    start = time.time()
    for _ in range(10):
        matmul(x).block_until_ready()
    rate = 10 * 2 * 512**3 / max(time.time() - start, 1e-9)
    return flops / (0.3 * rate)


def chunk_for(cfg: Config, step_s: float, target_s: float = CHUNK_TARGET_S) -> int:
    """cfg.chunk_steps, or where a chunk would take over twice ``target_s``, the longest chunk that
    divides eval_every and steps and fits ``target_s`` (at least one step)."""
    if cfg.chunk_steps * step_s <= 2 * target_s:
        return cfg.chunk_steps
    unit = math.gcd(cfg.eval_every, cfg.steps)
    fitting = [d for d in range(1, cfg.chunk_steps + 1) if unit % d == 0 and d * step_s <= target_s]
    return max(fitting, default=1)


def ensure_writable(run_dir: Path) -> None:
    """Create ``run_dir`` and check that files can be written in it: before anything compiles."""
    try:
        run_dir.mkdir(parents=True, exist_ok=True)
        probe = run_dir / ".write-test"
        probe.write_bytes(b"")
        probe.unlink()
    except OSError as e:
        raise ConfigError(f"cannot write the run directory {run_dir}: {e.strerror or e}") from None


def train(cfg: Config, out_dir: str | Path, progress: bool = True, resume: bool = False) -> Path:
    """Train ``cfg`` and write the run directory; with ``resume``, continue from its latest checkpoint."""
    ensure_writable(Path(out_dir))
    trainer = Trainer(cfg)
    if cfg.chunk_auto and jax.default_backend() == "cpu" and not resume:
        step_s = step_seconds_estimate(trainer)
        chunk = chunk_for(cfg, step_s)
        if chunk != cfg.chunk_steps:
            print(
                f"a step takes about {step_s:.2f} s here: chunks of {chunk} steps instead of "
                f"{cfg.chunk_steps}, so progress shows and a stop comes within seconds",
                file=sys.stderr,
            )
            cfg = dataclasses.replace(cfg, chunk_steps=chunk)
            trainer = Trainer(cfg)
    device = jax.devices()[0]
    n_devices = sharding.device_count_for(trainer.n_seeds, cfg.devices)
    mesh = sharding.seed_mesh(n_devices)
    check_memory(trainer, device, n_devices)
    primary = jax.process_index() == 0  # the one process that writes logs (multi-host runs)
    if cfg.steps % cfg.chunk_steps:
        raise ConfigError(f"steps ({cfg.steps}) must be a multiple of chunk_steps ({cfg.chunk_steps})")

    run_dir = Path(out_dir)
    metrics_path = run_dir / "metrics.jsonl"
    mngr = checkpoint_lib.manager(run_dir, cfg.checkpoint.keep)
    start_step = 0
    if resume:
        if mngr.latest_step() is None:
            raise checkpoint_lib.CheckpointError(f"{run_dir} has no checkpoint to resume from")
    elif metrics_path.exists() and metrics_path.stat().st_size:
        raise ConfigError(
            f"{run_dir} already holds a run (metrics.jsonl); choose another --out or --resume it"
        )
    labels = group_labels(trainer.groups)
    probe, grid = trainer.env.probe_states()
    meta = {
        "config": to_dict(cfg),
        "derived": vars(trainer.derived),
        "ranges": [g.range for g in trainer.groups],
        "methods": [g.method for g in trainer.groups],
        "groups": labels,
        "env": trainer.env.describe(),
        "versions": versions(),
        "device": str(device),
        "devices": n_devices,
        "command": " ".join(sys.argv),
    }
    (run_dir / "config.json").write_text(json.dumps(meta, indent=2))
    grid_dir = run_dir / "curriculum_grid"
    grid_dir.mkdir(exist_ok=True)
    np.savez(grid_dir / "grid.npz", **grid)

    n = trainer.n_seeds
    eval_base = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), EVAL_KEY_TAG)
    seed_index = jnp.asarray(np.tile(np.arange(cfg.seeds), len(trainer.groups)))

    def run(state):
        state, metrics = jax.vmap(trainer.chunk)(state)
        return state, reduce_chunk(metrics)

    run_chunk = jax.jit(sharding.per_device(run, mesh), donate_argnums=0)
    evaluate = jax.jit(sharding.per_device(jax.vmap(trainer.evaluate), mesh))
    score_grid = jax.jit(
        sharding.per_device(
            jax.vmap(trainer.curriculum_grid, (0, None, 0)),
            mesh,
            in_specs=(sharding.SEEDS, sharding.REPLICATED, sharding.SEEDS),
        )
    )

    log = MetricLog(metrics_path)
    state = trainer.init_all(mesh)
    last_checkpoint = 0
    if resume:
        skipped = []
        start_step, state, saved = checkpoint_lib.restore_newest_intact(
            mngr, state, with_buffers=True, on_skip=skipped.append
        )
        for message in skipped:
            print(f"skipped: {message}", file=sys.stderr)
        for step in [s for s in mngr.all_steps() if s > start_step]:
            aside = checkpoint_lib.set_aside(mngr, step)
            print(
                f"resuming from step {start_step:,}; the corrupt step {step} is kept as {aside}",
                file=sys.stderr,
            )
        log.sums = {k: np.asarray(v, np.float32) for k, v in saved["log"]["sums"].items()}
        log.counts = {k: np.asarray(v, np.float32) for k, v in saved["log"]["counts"].items()}
        last_checkpoint = start_step
        _truncate_rows(metrics_path, start_step)
        if not saved["buffers"]:
            print(
                "resuming without buffers: they restart empty, so the run is not an exact continuation",
                file=sys.stderr,
            )
    board = TensorBoard(run_dir, labels)
    bar = tqdm(
        total=cfg.steps,
        initial=start_step,
        unit="step",
        disable=not progress,
        dynamic_ncols=True,
        desc=f"{','.join(r.name for r in trainer.methods.rules)} {cfg.env} x{n}",
    )
    start = time.time()
    last_time, last_step = start, start_step
    postfix: dict[str, str] = {}  # the bar's: throughput of the last chunk, SR and MR of the last row

    def save_checkpoint(step: int) -> None:
        nonlocal last_checkpoint, last_save_time
        log_state = {
            "sums": {k: np.asarray(v).tolist() for k, v in log.sums.items()},
            "counts": {k: np.asarray(v).tolist() for k, v in log.counts.items()},
        }
        stop.saving = True
        try:
            checkpoint_lib.save(mngr, step, state, {**meta, "log": log_state}, cfg.checkpoint.buffers)
        finally:
            stop.saving = False
        last_checkpoint, last_save_time = step, time.time()
        stop.last_saved = f"step {step:,}"

    def log_step(step: int, stopped: bool = False) -> None:
        """Evaluate and write one row per seed. A stop's row (``stopped``) keeps the running
        training means, so a resumed run's rows equal an uninterrupted run's."""
        nonlocal last_time, last_step
        step_key = jax.random.fold_in(eval_base, step)
        keys = jax.vmap(lambda i: jax.random.fold_in(step_key, i))(seed_index)
        result = sharding.to_host(evaluate(state, keys))
        probs = np.asarray(sharding.to_host(score_grid(state, probe, keys)))
        counters = sharding.to_host(state.counters)
        lambdas = sharding.to_host((state.curriculum.lambda1, state.curriculum.lambda2))
        if primary:
            np.save(grid_dir / f"step_{step:010d}.npy", probs.astype(np.float16))
        train_means = log.means(clear=not stopped)
        now = time.time()
        sps = (step - last_step) * n / max(now - last_time, 1e-9)
        last_time, last_step = now, step
        env_steps = np.maximum(counters.env_steps, 1)
        rows = []
        for i in range(n):
            row = {
                "step": step,
                "seed": int(seed_index[i]),
                "group": i // cfg.seeds,
                "range": trainer.groups[i // cfg.seeds].range,
                "method": trainer.groups[i // cfg.seeds].method,
                "time": now - start,
                "seed_steps_per_second": sps,
                "curriculum/lambda1": _clean(lambdas[0][i]),
                "curriculum/lambda2": _clean(lambdas[1][i]),
                "curriculum/manual_resets": int(counters.manual_resets[i]),
                "curriculum/trials": int(counters.trials[i]),
                "curriculum/successes": int(counters.successes[i]),
                "curriculum/nonfinite_resets": int(counters.nonfinite_resets[i]),
                "curriculum/total_reset_steps": int(counters.reset_steps[i]),
                "curriculum/reset_step_fraction": float(counters.reset_steps[i] / env_steps[i]),
                "train/continuing_reward": float(counters.task_reward[i] / env_steps[i]),
            }
            if stopped:
                row["stopped"] = True
            row.update({k: _clean(v[i]) for k, v in result.items()})
            row.update({k: _clean(v[i]) for k, v in train_means.items()})
            rows.append(row)
        if primary:
            log.write(rows)
            board.write(rows, step)
        postfix.update(
            SR=f"{np.mean(result['eval/success_rate']):.2f}", MR=f"{np.mean(counters.manual_resets):.0f}"
        )
        bar.set_postfix(postfix)

    step = start_step
    last_save_time = time.time()
    stop = StopRequest()
    if resume:
        stop.last_saved = f"step {start_step:,}"
    save_every_s = 60.0 * cfg.checkpoint.every_minutes
    try:
        with stop:
            if not resume:
                log_step(0)
            while step < cfg.steps and not stop.requested:
                chunk_start = time.time()
                state, reduced = run_chunk(state)
                wait_for(reduced)
                stop.chunk_seconds = time.time() - chunk_start
                postfix["sps"] = f"{cfg.chunk_steps * n / stop.chunk_seconds:,.0f}"  # of this chunk
                bar.set_postfix(postfix)
                log.add(reduced)
                step += cfg.chunk_steps
                bar.update(cfg.chunk_steps)
                logged = step % cfg.eval_every == 0 or step == cfg.steps
                if logged:
                    log_step(step)
                due = logged and (step - last_checkpoint >= cfg.checkpoint.every or step == cfg.steps)
                # Bounded in wall time too: a kill loses minutes, whatever a step costs here.
                late = save_every_s > 0 and time.time() - last_save_time >= save_every_s
                if (due or late) and step > last_checkpoint and not stop.requested:
                    save_checkpoint(step)
            if stop.requested:
                if step > last_checkpoint:
                    save_checkpoint(step)
                bar.close()
                print(
                    f"stopped at step {step:,}: checkpoint saved; continue with --resume {run_dir}",
                    file=sys.stderr,
                )
                if step > last_step:
                    # Saved first, so a second Ctrl-C here loses only this row.
                    print("evaluating the stopped step (Ctrl-C again to skip)", file=sys.stderr)
                    log_step(step, stopped=True)
                print(f"metrics in {metrics_path}", file=sys.stderr)
                raise KeyboardInterrupt
    finally:
        board.close()
    bar.close()
    return run_dir
