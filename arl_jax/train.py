"""Command line: ``python -m arl_jax.train --env maze2d_1way --seeds 10``.

Config is built from the defaults (the paper's Table I), then ``--config FILE``
(a TOML file, or a name in configs/), then each ``--set key=value``, then the
dedicated flags (--env, --method, --seeds, --steps, --seed).
"""

from __future__ import annotations

import os
import signal
import sys


def _stop_before_the_run(signum, frame):
    """A signal while the command starts up (imports, config): one line, nothing written."""
    name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
    sys.stderr.write(f"{name}: stopped before the run began; nothing was written\n")
    os._exit(128 + signum)


if __name__ == "__main__":  # first, so a Ctrl-C during the imports below is not lost in them
    for _signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(_signum, _stop_before_the_run)

import argparse  # noqa: E402
import errno  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import envs  # noqa: E402
from arl_jax import config as config_lib  # noqa: E402
from arl_jax.algorithm.curriculum import RULES  # noqa: E402
from arl_jax.run import saved as saved_lib  # noqa: E402
from arl_jax.run.arguments import ArgumentParser  # noqa: E402

DISK_FULL = 3  # the exit code of a run stopped by a full disk (checkpoint.DiskFull)

# Values that live per seed in the TrainState, so one compiled program trains several at once.
SWEEPABLE = {
    "method": "sweep_method",
    "curriculum.lambda1": "curriculum.sweep_lambda1",
    "curriculum.lambda2": "curriculum.sweep_lambda2",
}


def sweep_overrides(sweeps: list[str]) -> list[str]:
    """``--sweep curriculum.lambda1=0,0.3`` -> ``--set curriculum.sweep_lambda1=0,0.3``."""
    out = []
    for item in sweeps:
        key, sep, values = item.partition("=")
        if not sep or key.strip() not in SWEEPABLE:
            raise config_lib.ConfigError(
                f"--sweep {item!r}: expected KEY=V1,V2,... with KEY one of {', '.join(SWEEPABLE)}"
            )
        if not [v for v in values.split(",") if v.strip()]:
            raise config_lib.ConfigError(f"--sweep {item!r}: give at least one value (KEY=V1,V2,...)")
        out.append(f"{SWEEPABLE[key.strip()]}={values}")
    return out


def build_parser() -> argparse.ArgumentParser:
    p = ArgumentParser(
        prog="python -m arl_jax.train",
        description="Train autonomous RL (reset-free) agents, all seeds in one jitted, vmapped program.",
        epilog="Settable keys for --set: " + ", ".join(config_lib.valid_keys()),
    )
    p.add_argument("--env", choices=envs.names(), help="environment (default: from config, maze2d_1way)")
    p.add_argument("--method", choices=sorted(RULES), help="curriculum method (default: ours)")
    p.add_argument("--seeds", type=int, help="seeds trained in parallel (default 10)")
    p.add_argument("--steps", type=int, help="env steps per seed (default 1,000,000)")
    p.add_argument("--seed", type=int, help="base random seed (default 0)")
    p.add_argument(
        "--config",
        help="TOML config file, or a name in configs/ (e.g. tiny, cpu); default: the paper's settings, "
        "or on a machine without a GPU or TPU the CPU preset (cpu), unless --paper",
    )
    p.add_argument(
        "--paper",
        action="store_true",
        help="the paper's settings even on a machine without a GPU or TPU (days there, not minutes)",
    )
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a config value, e.g. --set curriculum.lambda1=0.2 (repeatable)",
    )
    p.add_argument(
        "--sweep",
        action="append",
        default=[],
        metavar="KEY=V1,V2,...",
        help="train several values side by side in one program, --seeds seeds each; keys: "
        + ", ".join(SWEEPABLE)
        + " (e.g. method=ours,r3l,lnt,reset_rl,oracle_rl; lambda flags are paired, apply to the "
        "methods that read them (ours), and 'none' for both means no discriminator check)",
    )
    p.add_argument(
        "--resume",
        metavar="RUN_DIR",
        help="continue RUN_DIR from its latest checkpoint (its config; --steps, --set may extend it)",
    )
    p.add_argument("--out", help="run directory (default: runs/<env>-<method>-<time>)")
    p.add_argument(
        "--coordinator",
        metavar="HOST:PORT",
        help="multi-host run: address of process 0 for jax.distributed (or ARL_COORDINATOR); "
        "start the same command on every host with its --process-id",
    )
    p.add_argument("--num-processes", type=int, help="multi-host run: number of processes (hosts)")
    p.add_argument("--process-id", type=int, help="multi-host run: this process's index, 0 first")
    p.add_argument(
        "--coordinator-timeout",
        type=int,
        default=60,
        metavar="S",
        help="multi-host run: seconds to wait for the coordinator before giving up (default 60)",
    )
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")
    return p


def resume_config(run_dir: Path, config_file, overrides: list[str], flags: dict):
    """The saved run's config with the new overrides; refused if they change the state's shapes."""
    from arl_jax.run.run_dir import RunDirectory

    directory = RunDirectory(run_dir)
    directory.refuse_if_running()
    directory.check_rows()  # a damaged metrics.jsonl is refused now, not after the compile
    saved, pinned = saved_lib.saved_run(run_dir)
    cfg = config_lib.load(config_file, overrides, base=saved, **flags)
    done = max(directory.checkpoint_steps(), default=0)
    if cfg.steps < done:  # checked before anything is written (a resume rewrites config.json)
        raise config_lib.ConfigError(
            f"{run_dir} has done {done:,} steps; --steps {cfg.steps:,} is fewer: give at least {done:,}"
        )
    cfg = config_lib.load(None, [f"buffer.capacity={pinned.buffer.capacity}"], base=cfg)
    differences = saved_lib.shape_differences(saved, cfg)
    if differences:
        raise config_lib.ConfigError(
            f"cannot resume {run_dir} with a config that changes the train state: " + "; ".join(differences)
        )
    return cfg, run_dir, done


def finished(run_dir: Path, steps: int, done: int) -> str | None:
    """What to say where a resume has nothing to train: its newest checkpoint, intact as far as its
    metadata tells, is at ``steps``. None otherwise (a damaged newest checkpoint: the resume skips
    it and trains on)."""
    if done < steps:
        return None
    from arl_jax.run import checkpoint as checkpoint_lib

    if not checkpoint_lib.looks_intact(checkpoint_lib.manager(run_dir, keep=1, read_only=True), done):
        return None
    return (
        f"{run_dir} has trained all its {steps:,} steps: nothing to do (--steps N, N above {done:,}, "
        "trains it on)"
    )


def cpu_note(overrides: list[str], flags: dict) -> str:
    """What the paper's settings would cost on this machine (estimated before compiling anything),
    and what runs instead."""
    from arl_jax.algorithm.trainer import Trainer
    from arl_jax.run.runner import step_seconds_estimate

    paper = config_lib.load(None, overrides, **flags)
    hours = step_seconds_estimate(Trainer(paper)) * paper.steps / 3600
    return (
        f"no GPU or TPU here: the paper's settings would take about {hours:,.0f} hours on this machine "
        f"({paper.seeds} seeds x {paper.steps:,} steps; estimated from the step's FLOPs and a measured "
        "matmul rate). Training the CPU preset instead (configs/cpu.toml: 64-unit networks, batch 64, "
        "forward temperature 0.05; 4 seeds x 200,000 steps of maze2d_4way, minutes on two cores), with "
        "your flags on top; --paper runs the paper's settings anyway."
    )


def backend() -> str:
    import jax

    return jax.default_backend()


def has_accelerator() -> bool:
    """Whether JAX sees a GPU or TPU (it imports jax, so only after the arguments are read)."""
    return backend() != "cpu"


def main(argv: list[str] | None = None) -> int:
    """The command line, called in-process: the caller's signal handlers are restored after it."""
    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        return _main(argv, as_process=False)
    finally:  # a stopped run leaves Ctrl-C ignored while it unwinds (run.stops.StopRequest)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)


def _main(argv: list[str] | None, as_process: bool) -> int:
    """Exit codes: 0 done, 2 bad input (one line saying why), 3 the disk is full (what was saved
    before is intact), 130 stopped by Ctrl-C, 143 by SIGTERM."""
    args = build_parser().parse_args(argv)
    flags = {
        k: getattr(args, k)
        for k in ("env", "method", "seeds", "steps", "seed")
        if getattr(args, k) is not None
    }
    try:
        overrides = args.set + sweep_overrides(args.sweep)
        from arl_jax.run.distributed import initialize_distributed

        # Before any JAX call (the backend check below is one): jax.distributed must come first.
        initialize_distributed(
            args.coordinator, args.num_processes, args.process_id, args.coordinator_timeout
        )
        if args.resume:
            cfg, out, done = resume_config(Path(args.resume), args.config, overrides, flags)
            if said := finished(out, cfg.steps, done):
                print(said, file=sys.stderr)
                return 0
        else:
            config_file = args.config
            if config_file is None and not args.paper and not has_accelerator():
                print(cpu_note(overrides, flags), file=sys.stderr)
                config_file = "cpu"
            cfg = config_lib.load(config_file, overrides, **flags)
            # compute_dtype=auto is pinned here, so the run's config.json (and a resume on another
            # machine) names the dtype it trained with.
            cfg = config_lib.with_concrete_dtype(cfg, backend())
            methods = "+".join(cfg.sweep_method) or cfg.method
            out = args.out or Path("runs") / f"{cfg.env}-{methods}-{time.strftime('%Y%m%d-%H%M%S')}"
        from arl_jax.run.runner import train

        run_dir = train(
            cfg, out, progress=not args.no_progress, resume=bool(args.resume), hard_quit=as_process
        )
    except (config_lib.ConfigError, ValueError) as e:
        print(f"error: {e}", file=sys.stderr)
        return getattr(e, "exit_code", 2)  # checkpoint.DiskFull: DISK_FULL
    except OSError as e:  # e.g. the disk filled up while a metric row was written
        where = e.filename or "a file of the run"
        if e.errno == errno.ENOSPC:
            print(
                f"error: {where}: no space left on the disk; the rows written before are whole and the "
                "newest checkpoint is intact; free space, then continue with --resume",
                file=sys.stderr,
            )
            return DISK_FULL
        print(f"error: {where}: {e.strerror or e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt as e:  # a stop (stops.Stopped names its signal), or Ctrl-C before one
        return 128 + getattr(e, "signum", signal.SIGINT)
    print(f"run directory: {run_dir}")
    return 0


if __name__ == "__main__":
    # As a process, a stopped run keeps Ctrl-C ignored until it has exited: restoring the default
    # handler would let a late Ctrl-C break into JAX's exit-time cleanup with a traceback.
    sys.exit(_main(None, as_process=True))
