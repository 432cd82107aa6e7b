"""Stops: Ctrl-C and SIGTERM while a run trains, as a flag the host loop reads between chunks."""

from __future__ import annotations

import os
import signal
import sys
import time
from collections.abc import Callable

import jax
from tqdm import tqdm


class Stopped(KeyboardInterrupt):
    """The run stopped on a signal (``signum``: SIGINT for Ctrl-C, or SIGTERM)."""

    def __init__(self, signum: int = signal.SIGINT):
        super().__init__(signum)
        self.signum = signum


def _say(message: str, file=None) -> None:
    """A line on stderr that a progress bar drawn there does not run into (the bar is redrawn below)."""
    tqdm.write(message, file=sys.stderr)


class StopRequest:
    """Ctrl-C or SIGTERM asks the run to stop: before training starts (tracing, compiling, the
    step-0 evaluation) it ends with nothing saved, later after the chunk in flight, which is then
    saved and evaluated. It says at once which. A second signal quits without saving, except while
    a checkpoint is written: that one finishes first (a half-written one helps nobody).

    A flag rather than an exception, so the state donated to the running chunk is never lost, and
    no exception unwinds through XLA while it compiles. ``hard_quit`` (the command line as a
    process): the second signal ends the process at once with os._exit, since an interpreter
    shutting down while XLA compiles on its threads can crash.
    """

    def __init__(self, hard_quit: bool = False):
        self.hard_quit = hard_quit
        self.requested = False
        self.signum = signal.SIGINT
        self.saving = False
        self.training = False  # whether a chunk has been started
        self.chunk_seconds: float | None = None  # wall time of the last chunk
        self.last_saved = "none yet"  # the newest checkpoint, for the messages
        self.before_quit: Callable[[], None] = lambda: None  # what a quit tidies first
        self.previous = {}

    def _handle(self, signum, frame):
        name = "Ctrl-C" if signum == signal.SIGINT else signal.Signals(signum).name
        if self.saving:
            self.requested = True
            _say(f"{name}: a checkpoint is being written; the run stops once it is complete", file=sys.stderr)
            return
        if self.requested:
            _say(f"{name} again: quitting now; the newest checkpoint is {self.last_saved}", file=sys.stderr)
            self.quit()
        self.requested, self.signum = True, signum
        if not self.training and self.hard_quit:
            # Nothing to save yet, and a compile would hold a flag unread for minutes: stop now.
            _say(f"{name}: stopped before training started (nothing to save)", file=sys.stderr)
            self.quit(signum)
        if not self.training:
            _say(
                f"{name}: stopping before training starts (nothing to save) once the work in flight "
                "returns; Ctrl-C again quits at once",
                file=sys.stderr,
            )
            return
        if self.chunk_seconds is None:
            left = "the first chunk's time is not known yet: it compiled, then ran"
        elif self.chunk_seconds < 1:
            left = "under a second"
        else:
            left = f"about {self.chunk_seconds:.0f} s"
        _say(
            f"{name}: stopping after the chunk in flight ({left}); then a checkpoint is saved and the "
            "step evaluated. Ctrl-C again quits at once",
            file=sys.stderr,
        )

    def quit(self, signum: int = signal.SIGINT) -> None:
        self.before_quit()
        if self.hard_quit:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(128 + signum)
        raise Stopped(signum)

    def __enter__(self):
        # tqdm builds its write lock on first use, importing multiprocessing and making a semaphore;
        # in a handler, which can run inside any code (an import, a gc callback), that has failed.
        tqdm.get_lock()
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc):
        for sig, handler in self.previous.items():
            # After a stop a late Ctrl-C has nothing left to stop: ignored while the run unwinds (the
            # command line restores the handlers), so it cannot break into a destructor mid-exit.
            signal.signal(sig, signal.SIG_IGN if self.requested else handler)


def wait_for(tree) -> None:
    """Block until ``tree``'s arrays are computed, in short sleeps, so that a signal handler runs at
    once instead of after the computation (a blocking transfer holds Python off meanwhile)."""
    leaves = [x for x in jax.tree.leaves(tree) if hasattr(x, "is_ready")]
    while not all(x.is_ready() for x in leaves):
        time.sleep(0.005)  # at most this much later than a blocking wait, per chunk
