"""The host loop: compile once, run chunks, evaluate, log, show progress.

Nothing here runs inside the compiled step; it only moves small metric arrays
to the host between chunks.
"""

from __future__ import annotations

import dataclasses
import functools
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
from tqdm import tqdm
from tqdm.std import EMA

from arl_jax.algorithm import chunk as chunk_lib
from arl_jax.algorithm import evaluation as evaluation_lib
from arl_jax.algorithm import sharding
from arl_jax.algorithm.curriculum import group_labels
from arl_jax.algorithm.trainer import Trainer, trainer_for
from arl_jax.config import Config, ConfigError, to_dict
from arl_jax.run import checkpoint as checkpoint_lib
from arl_jax.run import compat
from arl_jax.run.host import check_memory, median, reduce_chunk, versions
from arl_jax.run.metric_log import MetricLog, TensorBoard, seed_rows
from arl_jax.run.run_dir import RunDirectory
from arl_jax.run.stops import Stopped, StopRequest, wait_for

EVAL_KEY_TAG = 0x5EED  # separates evaluation keys from training keys


def restart_rate(bar: tqdm, step: int) -> None:
    """Measure the bar's rate and ETA from now on: the steps so far include the first chunk's
    compile (a minute at the paper's sizes), which made the first ETA hours too long."""
    # tqdm's reset() less its redraw at 0, so the count never runs backwards on screen.
    bar.n = bar.last_print_n = bar.initial = step
    if bar.disable:
        return
    bar.last_print_t = bar.start_t = bar._time()
    bar._ema_dn, bar._ema_dt, bar._ema_miniters = (EMA(bar.smoothing) for _ in range(3))
    bar.refresh()


CHUNK_TARGET_S = 3.0  # wall time a shortened chunk aims at


# The paper-size step's FLOP rate over a 512x512 matmul's on a 2-core CPU: with 0.8 the estimate
# came out 0.69-1.18x the measured step at 2-10 seeds (benchmarks/RESULTS.md, "Other current
# figures"); the 0.3 it replaces would have made it 1.8-3.1x the step.
STEP_MATMUL_EFFICIENCY = 0.8


def matmul_flops_per_s() -> float:
    """This machine's float32 FLOP rate on a 512x512 matmul: the median of five timings of ten (one
    timing swings by a third on a shared CPU)."""
    x = jnp.ones((512, 512), jnp.float32)
    matmul = jax.jit(lambda a: a @ a)
    matmul(x).block_until_ready()
    rates = []
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(10):
            matmul(x).block_until_ready()
        rates.append(10 * 2 * 512**3 / max(time.perf_counter() - start, 1e-9))
    return median(rates)


def step_seconds_estimate(trainer: Trainer) -> float:
    """Seconds one step of all seeds takes on a CPU, estimated without compiling it: the step's
    FLOPs (XLA's count of the lowered program) at ``STEP_MATMUL_EFFICIENCY`` of the measured matmul
    rate."""
    shapes = jax.eval_shape(trainer.init_all)
    one_step = jax.vmap(lambda s: chunk_lib.one_step(trainer, s))
    flops = jax.jit(one_step).lower(shapes).cost_analysis().get("flops", 0.0)
    return flops / (STEP_MATMUL_EFFICIENCY * matmul_flops_per_s())


def chunk_for(cfg: Config, step_s: float, target_s: float = CHUNK_TARGET_S) -> int:
    """cfg.speed.chunk_steps, or where a chunk would take over twice ``target_s``, the longest chunk that
    divides eval_every and steps and fits ``target_s`` (at least one step)."""
    if cfg.speed.chunk_steps * step_s <= 2 * target_s:
        return cfg.speed.chunk_steps
    unit = math.gcd(cfg.eval_every, cfg.steps)
    fitting = [d for d in range(1, cfg.speed.chunk_steps + 1) if unit % d == 0 and d * step_s <= target_s]
    return max(fitting, default=1)


def sized_for_this_machine(cfg: Config, resume: bool) -> tuple[Config, Trainer]:
    """The config and its trainer; on a CPU (``chunk_auto``), with chunks short enough that
    progress shows and a stop comes within seconds."""
    trainer = trainer_for(cfg)
    if not cfg.speed.chunk_auto or jax.default_backend() != "cpu" or resume:
        return cfg, trainer
    step_s = step_seconds_estimate(trainer)
    # Every process of a multi-host run must compile the same chunk: process 0's measurement decides.
    chunk = sharding.from_process_zero(chunk_for(cfg, step_s))
    if chunk == cfg.speed.chunk_steps:
        return cfg, trainer
    print(
        f"a step takes about {step_s:.2f} s here: chunks of {chunk} steps instead of "
        f"{cfg.speed.chunk_steps}, so progress shows and a stop comes within seconds",
        file=sys.stderr,
    )
    cfg = dataclasses.replace(cfg, speed=dataclasses.replace(cfg.speed, chunk_steps=chunk))
    return cfg, trainer_for(cfg)


def train(
    cfg: Config, out_dir: str | Path, progress: bool = True, resume: bool = False, hard_quit: bool = False
) -> Path:
    """Train ``cfg`` and write the run directory; with ``resume``, continue from its latest checkpoint.

    A run that ends before its first checkpoint (rejected, failed, or stopped before training)
    leaves nothing behind: what it made in the run directory is removed. ``hard_quit``: see
    StopRequest."""
    run_dir = RunDirectory(out_dir)
    run_dir.check_writable()
    stop = StopRequest(hard_quit)
    if not resume and run_dir.path.is_dir() and jax.process_index() == 0:  # the folder's owner
        run_dir.refuse_if_running()
        run_dir.refuse_existing_run()  # before the lock: a refusal touches no file
    with stop:
        files = run_dir.snapshot() if resume and jax.process_index() == 0 else {}
        before = run_dir.create()
        if jax.process_index() == 0:  # the process that owns the folder (multi-host: its logs)
            run_dir.lock()

        def discard_unsaved() -> bool:
            """Undo a run that never trained: a new run's folder removed, a resume's put back."""
            if stop.training if resume else run_dir.has_checkpoint():
                return False
            run_dir.remove_new(before)
            run_dir.restore(files)
            return True

        stop.before_quit = discard_unsaved
        try:
            cfg, trainer = sized_for_this_machine(cfg, resume)
            Run(cfg, trainer, run_dir, resume, stop).loop(progress)
        except BaseException as e:
            if discard_unsaved() and isinstance(e, Stopped):
                undone = "left it as it was" if resume else "removed what the run made"
                print(f"nothing was saved; {undone} in {run_dir.path}", file=sys.stderr)
            raise
        finally:
            run_dir.unlock()
    return run_dir.path


@dataclasses.dataclass(frozen=True)
class Programs:
    """The jitted programs of a run, each over every seed (sharded along the seed mesh)."""

    chunk: Callable  # state -> (state, the chunk's reduced metrics); donates the state
    evaluate: Callable  # (state, keys) -> AS and SR of every seed
    score_grid: Callable  # (state, probe states, keys) -> C(s, a) of every seed on the probe grid

    @classmethod
    def of(cls, trainer: Trainer, mesh) -> Programs:
        evaluation = evaluation_lib.programs(trainer, mesh)
        return cls(
            chunk=chunk_lib.program(trainer, reduce_chunk, mesh),
            evaluate=evaluation.evaluate,
            score_grid=evaluation.score_grid,
        )


@functools.lru_cache(maxsize=4)
def programs_for(trainer: Trainer, mesh) -> Programs:
    """The programs of ``trainer`` (one per config: trainer_for) on ``mesh``, jitted once a process,
    so a later run of the config there reuses their traces."""
    return Programs.of(trainer, mesh)


class Run:
    """One training run's host loop: chunks, log steps, checkpoints, stops."""

    def __init__(self, cfg: Config, trainer: Trainer, run_dir: RunDirectory, resume: bool, stop: StopRequest):
        self.cfg, self.trainer, self.dir = cfg, trainer, run_dir
        device = jax.local_devices()[0]
        n_devices = sharding.device_count_for(trainer.n_seeds, cfg.speed.devices)
        mesh = sharding.seed_mesh(n_devices)
        check_memory(trainer, device, n_devices)
        self.primary = jax.process_index() == 0  # the one process that writes logs (multi-host runs)
        if cfg.steps % cfg.speed.chunk_steps:
            raise ConfigError(
                f"steps ({cfg.steps}) must be a multiple of speed.chunk_steps ({cfg.speed.chunk_steps})"
            )
        self.mngr = checkpoint_lib.manager(run_dir.path, cfg.checkpoint.keep)
        if resume and self.mngr.latest_step() is None:
            raise checkpoint_lib.CheckpointError(f"{run_dir.path} has no checkpoint to resume from")
        self.labels = group_labels(trainer.groups)
        self.probe, grid = trainer.env.probe_states()
        self.meta = self._meta(device, n_devices)

        self.eval_base = jax.random.fold_in(jax.random.PRNGKey(cfg.seed), EVAL_KEY_TAG)
        self.seed_index = jnp.asarray(trainer.seed_indices())
        self.programs = programs_for(trainer, mesh)
        self.log = MetricLog(run_dir.metrics)
        self.state = trainer.init_all(mesh)
        self.resume = resume
        self.step = self.last_checkpoint = self.last_step = 0
        self.stop = stop
        if resume:
            self._restore()
        # Only once the run is accepted (a resume restored its checkpoint): a refused command
        # leaves the folder's config.json as it was.
        run_dir.write_meta(self.meta, grid)
        self.log.board = TensorBoard(run_dir.path, self.labels)
        self.start = self.last_time = self.last_save_time = time.time()

    def _meta(self, device, n_devices: int) -> dict:
        trainer = self.trainer
        return {
            "format": compat.FORMAT,
            "config": to_dict(self.cfg),
            "derived": vars(trainer.derived),
            "ranges": [g.range for g in trainer.groups],
            "methods": [g.method for g in trainer.groups],
            "groups": self.labels,
            "env": trainer.env.describe(),
            "versions": versions(),
            "device": str(device),
            "devices": n_devices,
            "command": " ".join(sys.argv),
        }

    def _restore(self) -> None:
        """The newest intact checkpoint's state and log sums; later, corrupt ones set aside."""
        skipped = []
        start, self.state, saved = checkpoint_lib.restore_newest_intact(
            self.mngr, self.state, with_buffers=True, on_skip=skipped.append
        )
        # One line per skipped checkpoint; its folder is renamed so that new checkpoints can take
        # its step, and nothing is deleted.
        later = sorted((s for s in self.mngr.all_steps() if s > start), reverse=True)  # as tried
        for step, message in zip(later, skipped, strict=True):
            aside = checkpoint_lib.set_aside(self.mngr, step)
            print(f"skipped: {message}; kept as {aside.name}", file=sys.stderr)
        self.log.load_state(saved["log"])
        self.step = self.last_checkpoint = self.last_step = start
        self.stop.last_saved = f"step {start:,}"
        dropped = self.dir.truncate_rows(start)
        rows = f"; dropped the {dropped} metric rows logged after it" if dropped else ""
        print(f"resuming from the checkpoint at step {start:,} of {self.cfg.steps:,}{rows}", file=sys.stderr)
        if not saved["buffers"]:
            print(
                "resuming without buffers: they restart empty, so the run is not an exact continuation",
                file=sys.stderr,
            )

    def save_checkpoint(self) -> None:
        self.stop.saving = True
        try:
            meta = {**self.meta, "log": self.log.state()}
            checkpoint_lib.save(self.mngr, self.step, self.state, meta, self.cfg.checkpoint.buffers)
        finally:
            self.stop.saving = False
        self.last_checkpoint, self.last_save_time = self.step, time.time()
        self.stop.last_saved = f"step {self.step:,}"

    def log_step(self, stopped: bool = False) -> dict:
        """Evaluate and write one row per seed; returns the bar's SR and MR. A stop's row
        (``stopped``) keeps the running training means, so a resumed run's rows equal an
        uninterrupted run's."""
        step, trainer, n = self.step, self.trainer, self.trainer.n_seeds
        step_key = jax.random.fold_in(self.eval_base, step)
        keys = jax.vmap(lambda i: jax.random.fold_in(step_key, i))(self.seed_index)
        evaluation = sharding.to_host(self.programs.evaluate(self.state, keys))
        probs = np.asarray(sharding.to_host(self.programs.score_grid(self.state, self.probe, keys)))
        counters = sharding.to_host(self.state.counters)
        lambdas = sharding.to_host((self.state.curriculum.lambda1, self.state.curriculum.lambda2))
        if self.primary:
            self.dir.save_grid_probs(step, probs)
        means = self.log.means(clear=not stopped)
        now = time.time()
        sps = (step - self.last_step) * n / max(now - self.last_time, 1e-9)
        self.last_time, self.last_step = now, step
        groups = trainer.seed_groups()
        fixed = [
            {
                "step": step,
                "seed": int(self.seed_index[i]),
                "group": i // self.cfg.seeds,
                "range": groups[i].range,
                "method": groups[i].method,
                "time": now - self.start,
                "seed_steps_per_second": sps,
                **({"stopped": True} if stopped else {}),
            }
            for i in range(n)
        ]
        if self.primary:
            self.log.write(seed_rows(fixed, counters, lambdas, evaluation, means), step)
        return {
            "SR": f"{np.mean(evaluation['eval/success_rate']):.2f}",
            "MR": f"{np.mean(counters.manual_resets):.0f}",
        }

    def _due(self, logged: bool, late: bool) -> bool:
        """A checkpoint now: at a log step far enough from the last, at the end, or ``late``."""
        cfg = self.cfg
        far = self.step - self.last_checkpoint >= cfg.checkpoint.every or self.step == cfg.steps
        return ((logged and far) or late) and self.step > self.last_checkpoint and not self.stop.requested

    def _agree(self) -> bool:
        """Whether a checkpoint is late (bounded in wall time too: a kill loses minutes, whatever a
        step costs here), and any stop, as every process sees them: each answer depends on what one
        process saw (its clock, a signal), and a save or a stop that one process of a multi-host
        run makes alone waits forever on the others."""
        every = self.cfg.checkpoint.every_minutes
        late = every > 0 and time.time() - self.last_save_time >= 60.0 * every
        stop, late = sharding.any_process(self.stop.requested, late)
        self.stop.requested |= stop  # a stop on one process stops them all
        return late

    def loop(self, progress: bool) -> None:
        """Chunks until ``cfg.steps`` or a stop; a stop saves, logs its step and raises
        KeyboardInterrupt."""
        cfg, n = self.cfg, self.trainer.n_seeds
        names = ",".join(r.name for r in self.trainer.methods.rules)
        bar = tqdm(
            total=cfg.steps,
            initial=self.step,
            unit="step",
            disable=not progress,
            dynamic_ncols=True,
            desc=f"{names} {cfg.env} x{n}",
        )
        postfix: dict[str, str] = {}  # the bar's: throughput of the last chunk, SR and MR of the last row
        try:
            if not self.resume and not self.stop.requested:
                postfix.update(self.log_step())
                bar.set_postfix(postfix)
            if self.stop.requested:  # before any chunk: nothing trained, nothing to save
                bar.close()
                self._stopped_before_training()
            self.stop.training = first_chunk = True
            # A resumed process compiles the evaluation at its first log step (a new run did so at
            # step 0, before training): time the ETA from after it too, not from a compile.
            first_log_compiles = self.resume
            while self.step < cfg.steps and not self.stop.requested:
                chunk_start = time.time()
                self.state, reduced = self.programs.chunk(self.state)
                wait_for(reduced)
                seconds = time.time() - chunk_start
                if not first_chunk:  # the first one's time is mostly its compile
                    self.stop.chunk_seconds = seconds
                postfix["sps"] = f"{cfg.speed.chunk_steps * n / seconds:,.0f}"  # of this chunk
                bar.set_postfix(postfix)
                self.log.add(reduced)
                self.step += cfg.speed.chunk_steps
                bar.update(cfg.speed.chunk_steps)
                if first_chunk:  # it compiled: time the rate and the ETA from its end
                    restart_rate(bar, self.step)
                    first_chunk = False
                logged = self.step % cfg.eval_every == 0 or self.step == cfg.steps
                if logged:
                    postfix.update(self.log_step())
                    if first_log_compiles:
                        restart_rate(bar, self.step)
                        first_log_compiles = False
                    bar.set_postfix(postfix)
                late = self._agree()  # every chunk: it also shares any process's stop
                if self._due(logged, late):
                    self.save_checkpoint()
            if self.stop.requested:
                bar.close()
                self._stopped()
        finally:
            self.log.close()
            bar.close()

    def _stopped_before_training(self) -> None:
        if self.resume:
            print(
                f"stopped before the first chunk: nothing new to save; {self.dir.path} is as it was at "
                f"step {self.step:,} (continue with --resume {self.dir.path})",
                file=sys.stderr,
            )
        else:
            print("stopped before the first chunk: nothing to save", file=sys.stderr)
        raise Stopped(self.stop.signum)

    def _stopped(self) -> None:
        if self.step > self.last_checkpoint:
            self.save_checkpoint()
        print(
            f"stopped at step {self.step:,}: checkpoint saved; continue with --resume {self.dir.path}",
            file=sys.stderr,
        )
        if self.step > self.last_step:
            # Saved first, so a second Ctrl-C here loses only this row.
            print("evaluating the stopped step (Ctrl-C again to skip)", file=sys.stderr)
            self.log_step(stopped=True)
        print(f"metrics in {self.dir.metrics}", file=sys.stderr)
        raise Stopped(self.stop.signum)
