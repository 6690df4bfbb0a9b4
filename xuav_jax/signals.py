"""SIGINT, SIGTERM, SIGHUP and SIGQUIT at any moment of a command: one line, exit status 128 +
the signal (130, 143, 129, 131), nothing half-written, within a second.

SIGHUP (the terminal closed, an ssh session dropped) and SIGQUIT (Ctrl-\\) are stops like
SIGTERM: a training run checkpoints and exits.  SIGQUIT therefore dumps no core or stacks; a
stack dump on demand is ``faulthandler``'s job (``python -X faulthandler`` with SIGABRT), not
the job of a key a user may press to stop a run.

Python runs a signal handler only once the main thread is back in the interpreter, so a Ctrl-C
during an XLA compilation (tens of seconds in C++) would be held until the compilation ends.
:class:`Stopper` therefore also has the C-level handler write the signal's number to a pipe
(``signal.set_wakeup_fd``) that a watcher thread reads at once:

* while nothing worth keeping is in flight (parsing, the env build, the first compilation, a
  run folder with no training yet) it waits for any file write in progress (:attr:`Stopper.lock`),
  runs the ``on_abort`` callbacks (a training run removes the folder it made), prints one line
  and exits with ``128 + signal``;
* once a training run holds progress (:meth:`Stopper.keep`), it prints one line saying the current
  call is being finished, and the loop saves a checkpoint and stops (:attr:`Stopper.signal`).

Each signal is decided once, by the watcher alone, under one lock with the mode switches
(:meth:`Stopper.keep`, :meth:`Stopper.abort_mode`): the signal either becomes the loop's
:attr:`~Stopper.signal` (the loop stops with its checkpoint line) or exits at once (the exit
line), never both.  :meth:`Stopper.abort_mode` returns a signal the loop was handed but had not
acted on yet, so the loop can still stop on it.

Every command installs one (:func:`xuav_jax.cli.main`); :func:`active` is the installed one.
Before that, while ``python -m xuav_jax.<command>`` imports JAX and MuJoCo (seconds),
:func:`stop_quietly_while_starting` ends the program in one line (nothing is written then).
"""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP, signal.SIGQUIT)
_active: list["Stopper"] = []


def active() -> "Stopper | None":
    """The installed :class:`Stopper`, or None (library use outside a command)."""
    return _active[-1] if _active else None


def name(signum: int | None) -> str:
    """``SIGINT`` for 2, ``SIGTERM`` for 15."""
    try:
        return signal.Signals(signum).name
    except (TypeError, ValueError):
        return f"signal {signum}"


def exit_status(signum: int) -> int:
    """The shell's status of a program stopped by ``signum``: 130 for SIGINT, 143 for SIGTERM, 129 SIGHUP, 131 SIGQUIT."""
    return 128 + int(signum)


def stop_quietly_while_starting() -> None:
    """:data:`SIGNALS` from now until a :class:`Stopper` is installed: one line, exit 128 + signal."""
    def handler(signum, _frame):
        with contextlib.suppress(Exception):
            print(f"\nstopped by {name(signum)} while starting; nothing was written", file=sys.__stderr__ or sys.stderr, flush=True)
        os._exit(exit_status(signum))

    if threading.current_thread() is threading.main_thread():
        for s in SIGNALS:
            signal.signal(s, handler)


class Stopper:
    """:data:`SIGNALS` handling of one command (a context manager; only in the main thread)."""

    def __init__(self, name: str = "stopped"):
        self.name = name
        self.signal: int | None = None
        self.lock = threading.RLock()
        """held while a file the stop must not cut is written; the watcher takes it before it exits"""
        self._abort: list = []
        self._mode = threading.Lock()
        """taken by the watcher while it decides a signal and by the mode switches"""
        self._keeping = None
        self._told = False
        self._pipe = None
        self._old = None

    def on_abort(self, callback) -> None:
        """Call ``callback()`` before exiting on a signal that arrives while nothing is kept."""
        self._abort.append(callback)

    def keep(self, message: str) -> None:
        """From now on a signal lets the loop finish its call (``message`` is the line printed);
        the loop reads :attr:`signal` and saves a checkpoint."""
        with self._mode:
            self._keeping = message

    @property
    def keeping(self) -> bool:
        """Whether a signal now lets the loop finish its call (:meth:`keep`)."""
        return self._keeping is not None

    def forget(self, callback) -> None:
        """No longer call ``callback`` on a stop."""
        if callback in self._abort:
            self._abort.remove(callback)

    def abort_mode(self) -> int | None:
        """Back to exiting at once on a signal (the run holding progress has ended); returns the
        signal that arrived while keeping (None if none did): from here no signal is both the
        loop's and an exit."""
        with self._mode:
            self._keeping = None
            return self.signal

    # --------------------------------------------------------------------- installation

    def __enter__(self) -> "Stopper":
        if threading.current_thread() is not threading.main_thread():
            return self  # signals reach only the main thread; nothing to install
        r, w = os.pipe()
        os.set_blocking(w, False)
        self._pipe = (r, w)
        handler = lambda signum, _frame: None  # noqa: E731  (the C-level handler's byte on the pipe is what counts)
        self._old = ({s: signal.signal(s, handler) for s in SIGNALS}, signal.set_wakeup_fd(w))
        threading.Thread(target=self._watch, name="xuav-signals", daemon=True).start()
        _active.append(self)
        return self

    def __exit__(self, *exc) -> None:
        if self._pipe is None:
            return
        handlers, fd = self._old
        signal.set_wakeup_fd(fd)
        for s, h in handlers.items():
            signal.signal(s, h)
        _active.remove(self)
        r, w = self._pipe
        self._pipe = None
        os.set_blocking(w, True)
        os.write(w, b"\0")  # ends the watcher, which closes the pipe

    def _watch(self) -> None:
        r, w = self._pipe
        while True:
            byte = os.read(r, 1)
            if not byte or byte == b"\0":
                os.close(r)
                os.close(w)
                return
            signum = byte[0]
            with self._mode:
                keeping = self._keeping
                if keeping is not None:
                    self.signal = self.signal or signum
            if keeping is None:
                self._exit(signum)
            if not self._told:
                self._told = True
                with contextlib.suppress(Exception):  # after SIGHUP the terminal may be gone
                    print(f"\n{name(signum)}: {keeping}", file=sys.__stderr__ or sys.stderr, flush=True)

    def _exit(self, signum: int) -> None:
        with self.lock:  # no file is being written now, and none will be
            notes = []
            for callback in self._abort:
                with contextlib.suppress(Exception):
                    notes.append(callback() or "")
            with contextlib.suppress(Exception):
                sys.stdout.flush()
            with contextlib.suppress(Exception):
                said = "; ".join(n for n in notes if n)
                print(f"\n{self.name} by {name(signum)}{'; ' + said if said else ''}; nothing half-written is left",
                      file=sys.__stderr__ or sys.stderr, flush=True)
            os._exit(exit_status(signum))
