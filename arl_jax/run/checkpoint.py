"""Orbax checkpoints of the whole seed-stacked TrainState, with the config and versions.

A checkpoint is a step folder under ``RUN_DIR/checkpoints`` holding the items ``state`` (every
non-empty array of the TrainState but the buffers, keyed by its tree path), ``buffers`` (the
replay buffers, unless turned off) and ``meta`` (JSON: step, config, derived values, versions,
whether buffers are inside, and the host loop's metric accumulators, so that a resumed run logs
exactly what an uninterrupted one would).
Orbax writes a step to a temporary folder and renames it when complete, so a half-written
checkpoint is never listed as a step.
"""

from __future__ import annotations

import contextlib
import errno
import gc
import logging
import os
import shutil
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from arl_jax.algorithm import sharding
from arl_jax.run import compat

BUFFER_FIELDS = ("forward_buffer", "reset_buffer")
FAILED_READ_SETTLE_S = 0.5


class CheckpointError(ValueError):
    """A missing, corrupt or incompatible checkpoint."""


class DiskFull(CheckpointError):
    """No room for a checkpoint on the run's disk; what was saved before is intact."""

    exit_code = 3  # train.DISK_FULL


class CorruptCheckpoint(CheckpointError):
    """A checkpoint whose files cannot be read (an older one may still be intact)."""


class _ExpectedOrbaxNotes(logging.Filter):
    """Orbax notes, for each item of a step it restores, that the item has no metadata file of its
    own; ours never do (the step's metadata describes them), so the note only alarms a reader."""

    def filter(self, record: logging.LogRecord) -> bool:
        return not record.getMessage().startswith("Metadata file does not exist")


logging.getLogger("absl").addFilter(_ExpectedOrbaxNotes())


def _is_closed_loop_callback(error: BaseException | None) -> bool:
    """TensorStore's read callbacks left over from a failed read, arriving at an Orbax event loop
    that has closed: RuntimeError("Event loop is closed") from asyncio's call_soon_threadsafe."""
    return isinstance(error, RuntimeError) and str(error) == "Event loop is closed"


def _quiet_hook(hook):
    def filtered(args):
        if not _is_closed_loop_callback(args.exc_value):
            hook(args)

    return filtered


threading.excepthook = _quiet_hook(threading.excepthook)
sys.unraisablehook = _quiet_hook(sys.unraisablehook)


@contextlib.contextmanager
def _logging_off() -> Iterator[None]:
    """Python's logging off (Orbax's absl reports of a failed write), stderr itself left alone: a
    stop's message printed during a save must still be seen."""
    loggers = [logging.getLogger(), logging.getLogger("absl")]
    levels = [logger.level for logger in loggers]
    for logger in loggers:
        logger.setLevel(logging.CRITICAL + 1)
    try:
        yield
    finally:
        for logger, level in zip(loggers, levels, strict=True):
            logger.setLevel(level)


@contextlib.contextmanager
def _quiet() -> Iterator[None]:
    """Reads of a damaged checkpoint make Orbax, TensorStore and asyncio report the failure on their
    own (absl warnings, tracebacks, C++ status dumps written straight to the stderr file
    descriptor), hundreds of lines for one bad file; the caller says it in one line instead. So
    while a checkpoint is read, Python's logging is off and file descriptor 2 goes to a scratch
    file that is thrown away."""
    sys.stderr.flush()
    saved = os.dup(2)
    try:
        with _logging_off(), tempfile.TemporaryFile() as sink:
            os.dup2(sink.fileno(), 2)
            try:
                yield
            except BaseException:
                # A failed read leaves TensorStore callbacks running on Orbax's event-loop threads for
                # a moment (they print "Event loop is closed" tracebacks): let them print here. Its
                # failed asyncio tasks say "Task exception was never retrieved" when collected, which
                # on a loaded machine came after this block: collect them here too.
                time.sleep(FAILED_READ_SETTLE_S)
                gc.collect()
                raise
            finally:
                sys.stderr.flush()
                os.dup2(saved, 2)
    finally:
        os.close(saved)


def _is_buffer(name: str) -> bool:
    return name.startswith(tuple(f".{f}" for f in BUFFER_FIELDS))


def _flatten(tree, buffers: bool) -> dict[str, np.ndarray]:
    """Path -> array for every non-empty leaf (Orbax refuses zero-size arrays) of the buffers
    (``buffers=True``) or of everything else."""
    out = {}
    for path, leaf in jax.tree_util.tree_leaves_with_path(tree):
        name = jax.tree_util.keystr(path)
        if _is_buffer(name) == buffers and np.size(leaf):
            out[name] = leaf
    return out


def _unflatten(arrays: dict[str, Any], template):
    """Put restored arrays into ``template``'s tree; leaves absent from ``arrays`` keep the template's."""
    paths, treedef = jax.tree_util.tree_flatten_with_path(template)
    leaves = [arrays.get(jax.tree_util.keystr(p), leaf) for p, leaf in paths]
    return jax.tree_util.tree_unflatten(treedef, leaves)


def tree_nbytes(tree) -> int:
    return sum(np.size(x) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))


def manager(run_dir: str | Path, keep: int, read_only: bool = False) -> ocp.CheckpointManager:
    sharding.barrier()  # Orbax syncs the processes over gloo here: all arrive first
    # A read-only manager logs three absl warnings about the options it overrides: noise to a reader.
    with _logging_off() if read_only else contextlib.nullcontext():
        options = ocp.CheckpointManagerOptions(
            max_to_keep=keep, create=not read_only, enable_async_checkpointing=False, read_only=read_only
        )
        return ocp.CheckpointManager(Path(run_dir).resolve() / "checkpoints", options=options)


def save(mngr: ocp.CheckpointManager, step: int, state, meta: dict, include_buffers: bool) -> None:
    """Save ``state`` at ``step``; fails before writing if the host cannot hold a copy."""
    import psutil

    items = {"state": _flatten(state, buffers=False)}
    if include_buffers:
        items["buffers"] = _flatten(state, buffers=True)
    need = sum(tree_nbytes(v) for v in items.values())
    have = psutil.virtual_memory().available
    if need > 0.9 * have:
        raise CheckpointError(
            f"a checkpoint at step {step} needs {need / 2**30:.1f} GiB of host memory and "
            f"{have / 2**30:.1f} GiB are free; set --set checkpoint.buffers=false to leave the buffers out"
        )
    args = {k: ocp.args.StandardSave(v) for k, v in items.items()}
    args["meta"] = ocp.args.JsonSave({**meta, "step": step, "buffers": include_buffers})
    folder = Path(mngr.directory)
    free = shutil.disk_usage(folder).free
    if need > free:
        raise DiskFull(
            f"{folder}: no room for the checkpoint at step {step}: it needs about {size(need)} and "
            f"{size(free)} are free; {_what_is_kept(mngr, step)}"
        )
    sharding.barrier()
    try:
        with _logging_off():  # a failed write makes Orbax log its tracebacks; the caller says it in one line
            mngr.save(step, args=ocp.args.Composite(**args), force=True)
            mngr.wait_until_finished()
    except Exception as e:  # a full disk, a vanished folder: Orbax wraps the OSError in its own types
        # Orbax writes into STEP.orbax-checkpoint-tmp (older versions: ...-tmp-<time>) and renames it
        # when done: a partial one must not stay, filling the disk and waiting for --resume.
        for partial in folder.glob(f"{step}.orbax-checkpoint-tmp*"):
            shutil.rmtree(partial, ignore_errors=True)
        cause, kept = _root_cause(e), _what_is_kept(mngr, step)
        reason = (
            cause.strerror if isinstance(cause, OSError) and cause.strerror else str(cause).split("\n")[0]
        )
        if _is_disk_full(cause):
            raise DiskFull(
                f"{folder}: the disk filled up while the checkpoint at step {step} was written (about "
                f"{size(need)}; {size(shutil.disk_usage(folder).free)} free now); the partial checkpoint "
                f"was removed; {kept}"
            ) from None
        raise CheckpointError(
            f"checkpoint step {step} could not be written to {folder}: {reason}; {kept}"
        ) from None


def size(n_bytes: float) -> str:
    """A size in the unit that fits it: 640 KiB, 12.3 MiB, 1.50 GiB."""
    for unit, scale in (("GiB", 2**30), ("MiB", 2**20), ("KiB", 2**10)):
        if n_bytes >= scale:
            return f"{n_bytes / scale:.3g} {unit}" if unit != "GiB" else f"{n_bytes / scale:.2f} GiB"
    return f"{int(n_bytes)} bytes"


def _what_is_kept(mngr: ocp.CheckpointManager, step: int) -> str:
    """What a failed save at ``step`` leaves behind, and how to go on, in words."""
    folder = Path(mngr.directory)
    earlier = [s for s in mngr.all_steps() if s < step]
    if not earlier:
        return "no checkpoint was saved before it, so nothing of the run is kept; free space and train again"
    return (
        f"kept: the checkpoint at step {max(earlier):,} and the metrics so far; free space, then "
        f"continue with --resume {folder.parent}"
    )


def _is_disk_full(error: BaseException) -> bool:
    if isinstance(error, OSError) and error.errno == errno.ENOSPC:
        return True
    text = str(error)
    return "RESOURCE_EXHAUSTED" in text or "No space left" in text or "Failed writing" in text


def _root_cause(error: BaseException) -> BaseException:
    while error.__cause__ is not None or error.__context__ is not None:
        error = error.__cause__ or error.__context__
    return error


def read_meta(mngr: ocp.CheckpointManager, step: int) -> dict:
    try:
        with _quiet():
            return mngr.restore(step, args=ocp.args.Composite(meta=ocp.args.JsonRestore())).meta
    except Exception as e:  # Orbax raises many types for a damaged folder
        raise CorruptCheckpoint(
            f"checkpoint step {step} in {mngr.directory} is corrupt ({type(e).__name__})"
        ) from None


def looks_intact(mngr: ocp.CheckpointManager, step: int) -> bool:
    """Whether ``step``'s meta and its state's array metadata read back (the arrays themselves are
    read only by a restore)."""
    try:
        read_meta(mngr, step)
    except CheckpointError:
        return False
    return _saved_shapes(mngr, step, "state") is not None


def _saved_shapes(mngr: ocp.CheckpointManager, step: int, item: str) -> dict[str, tuple] | None:
    """Path -> shape of the arrays saved in one item, from Orbax's metadata; None if unreadable."""
    try:
        with _quiet():
            metadata = ocp.StandardCheckpointer().metadata(Path(mngr.directory) / str(step) / item)
        return {name: tuple(leaf.shape) for name, leaf in metadata.item_metadata.items()}
    except Exception:
        return None


def _misfit(saved: dict[str, tuple], wanted: dict[str, Any]) -> str | None:
    """What differs between the saved arrays and the ones this config needs, or None."""
    problems = []
    for name, leaf in wanted.items():
        if name not in saved:
            problems.append(f"{name} is not saved")
        elif saved[name] != tuple(leaf.shape):
            problems.append(f"{name} saved with shape {saved[name]}, this config needs {tuple(leaf.shape)}")
    problems += [f"{name} is saved but this config has no such array" for name in saved if name not in wanted]
    if not problems:
        return None
    more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
    return problems[0] + more


def restore(mngr: ocp.CheckpointManager, step: int, template, include_buffers: bool):
    """The saved TrainState at ``step`` in the shape of ``template`` (abstract or concrete); the
    buffers stay the template's unless ``include_buffers``. A checkpoint whose arrays do not fit
    the template, or whose files are damaged, raises CheckpointError saying which."""
    # Restored arrays take the template's sharding: a run resumes on any number of devices.
    shapes = jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=getattr(x, "sharding", None)), template
    )
    wanted = {"state": _flatten(shapes, buffers=False)}
    if include_buffers:
        wanted["buffers"] = _flatten(shapes, buffers=True)
    where = f"checkpoint step {step} in {mngr.directory}"
    missing, old_rows = {}, []
    for item, arrays in wanted.items():
        saved = _saved_shapes(mngr, step, item)
        if saved is None:
            raise CorruptCheckpoint(f"{where} is corrupt: the metadata of its {item!r} arrays cannot be read")
        missing.update(
            {name: arrays.pop(name) for name in set(compat.ADDED_LEAVES) - set(saved) if name in arrays}
        )
        for name, leaf in arrays.items():
            if compat.is_old_rows(name, saved.get(name), leaf.shape):
                arrays[name] = jax.ShapeDtypeStruct(saved[name], leaf.dtype, sharding=leaf.sharding)
                old_rows.append(name)
        misfit = _misfit(saved, arrays)
        if misfit:
            raise CheckpointError(f"{where} does not fit this config: {misfit}")
    args = {item: ocp.args.StandardRestore(arrays) for item, arrays in wanted.items()}
    try:
        with _quiet():
            restored = mngr.restore(step, args=ocp.args.Composite(**args))
    except Exception as e:
        first_line = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        first_line = first_line.split(" See full TensorStore details")[0]  # then a repr of the spec
        raise CorruptCheckpoint(f"{where} is corrupt: {first_line}") from None
    arrays = dict(restored["state"])
    arrays.update({name: np.full(x.shape, compat.ADDED_LEAVES[name], x.dtype) for name, x in missing.items()})
    if include_buffers:
        buffers = restored["buffers"]
        arrays.update({k: compat.with_new_columns(v) if k in old_rows else v for k, v in buffers.items()})
    return _unflatten(arrays, template)


def restore_newest_intact(
    mngr: ocp.CheckpointManager, template, with_buffers: bool, on_skip: Callable[[str], None]
) -> tuple[int, Any, dict]:
    """The newest checkpoint that reads back whole: its step, state and meta. Corrupt newer ones are
    passed over, each reported through ``on_skip``; buffers are restored where ``with_buffers`` and
    the checkpoint holds them. CheckpointError if there is none, or one does not fit the template."""
    sharding.barrier()
    steps = sorted(mngr.all_steps(), reverse=True)
    if not steps:
        raise CheckpointError(f"{mngr.directory} has no checkpoint")
    for step in steps:
        try:
            meta = read_meta(mngr, step)
            return step, restore(mngr, step, template, with_buffers and meta["buffers"]), meta
        except CorruptCheckpoint as e:
            on_skip(str(e))
    raise CheckpointError(
        f"no intact checkpoint in {mngr.directory} (tried steps {', '.join(map(str, steps))})"
    )


def set_aside(mngr: ocp.CheckpointManager, step: int) -> Path:
    """Rename a corrupt step's folder so that new checkpoints can take its step; nothing is deleted."""
    folder = Path(mngr.directory) / str(step)
    aside = folder.with_name(f"{step}.corrupt")
    n = 1
    while aside.exists():
        aside, n = folder.with_name(f"{step}.corrupt-{n}"), n + 1
    folder.rename(aside)
    mngr.reload()
    return aside
