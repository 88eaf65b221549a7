"""The ``retro-lmi`` command line.

Exit status, every command:

* 0 (:data:`EXIT_OK`) yes: Assumption 1 holds, the gains are verified, the file is written;
* 1 (:data:`EXIT_NEGATIVE`) no: Assumption 1 fails, a design is not stable where it
  promised, a solver found no answer that passes the re-check;
* 2 (:data:`EXIT_BAD_INPUT`) bad input: one line ``retro-lmi: error: ...`` naming the
  thing. Only retro_lmi's own exceptions (:mod:`retro_lmi.exceptions`) and file errors
  (``OSError``) are bad input, and usage errors (an unknown option, a missing argument, a
  value of the wrong type: one line too, not click's box);
* 3 (:data:`EXIT_UNDECIDED`) undecided: the arithmetic or the budget could not decide;
  the output says why and what to try;
* 4 (:data:`EXIT_INTERNAL`) internal error, a bug: one line naming the exception
  (``--debug`` prints the traceback). A plain ``ValueError``, ``LinAlgError``,
  ``IndexError`` and any other exception not raised on purpose is one;
* 130 / 143: interrupted (Ctrl-C / SIGTERM): one line saying what was saved and how to
  resume.

Budgets and signals hold (:func:`main`): the command runs in a child process and the
``retro-lmi`` process watches it. SIGINT / SIGTERM reach the run, which saves its
checkpoint and ends with the one line; a run still inside a long C call (a solver's
setup or iteration, a big sparse operation, where no Python signal handler can run)
after :data:`INTERRUPT_GRACE` seconds is ended by the watchdog, which prints the same
line and exits 130 / 143. ``check --budget B`` is also a hard limit: a run not done
``B + max(0.1 B, 5 s)`` after the process started (less a reserve for ending it) is
ended with exit status 3 (undecided) and one line. Checkpoints are written atomically
(a temporary file renamed over the old one), so ending the run never leaves a half
written file; the watchdog removes the temporary file a write left behind.
``RETRO_LMI_WATCHDOG=0`` runs in one process (the same limits, kept by a thread: they
then hold only where the run releases the GIL).

``--version`` prints ``retro-lmi VERSION``; ``--debug`` is accepted anywhere on the
command line; ``--help`` is click's plain help (:class:`~retro_lmi.cli.common.Group`,
:class:`~retro_lmi.cli.common.Command`).

Every command runs inside :func:`~retro_lmi.cli.common._errors` (as a decorator or a
``with`` block), the one place that maps exceptions to these statuses; the shared
machinery (the Typer app, the exit statuses, loading, progress, option checks) is
:mod:`retro_lmi.cli.common`.

Layout: one module per command (:mod:`~retro_lmi.cli.check`, :mod:`~retro_lmi.cli.design`,
:mod:`~retro_lmi.cli.verify`, :mod:`~retro_lmi.cli.simulate`, :mod:`~retro_lmi.cli.isolate`,
:mod:`~retro_lmi.cli.grid`, :mod:`~retro_lmi.cli.examples`, :mod:`~retro_lmi.cli.report`,
:mod:`~retro_lmi.cli.audit`),
each a thin caller of the library that imports only :mod:`retro_lmi.cli.common` and the
library. This module registers them on the app, in the order ``retro-lmi --help`` lists
them, and defines :func:`main` (the ``retro-lmi`` console script).
"""

from __future__ import annotations

import json
import os
import re
import select
import shlex
import signal
import sys
import threading
import time
import warnings
from pathlib import Path
from typing import Any

from . import audit, check, design, discretize, examples, grid, isolate, report, simulate, verify
from . import common as _common
from .common import (  # noqa: F401 - re-exported for scripts and tests
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_NEGATIVE,
    EXIT_OF_VERDICT,
    EXIT_OK,
    EXIT_UNDECIDED,
    Command,
    ExampleOpt,
    JsonOpt,
    QuietOpt,
    SystemArg,
    Terminated,
    _bad_input,
    _check_brute_size,
    _check_output,
    _check_parallel,
    _errors,
    _fail,
    _first_line,
    _fmt_num,
    _fmt_subset,
    _human,
    _load_system,
    _positive,
    _print_json,
    _progress,
    _progress_columns,
    app,
)
from .examples import examples_cmd  # noqa: F401 - re-exported
from .report import strict_exit_status  # noqa: F401 - re-exported

# the commands, in the order of ``retro-lmi --help``
# (each a :class:`~retro_lmi.cli.common.Command`: click's help, plain sentences)
app.command(cls=Command)(check.check)
app.command(cls=Command)(design.design)
app.command(cls=Command)(verify.verify)
app.command(cls=Command)(simulate.simulate)
app.command(cls=Command)(isolate.isolate)
app.command(cls=Command)(grid.grid)
app.command("examples", cls=Command)(examples.examples_cmd)
app.command("report", cls=Command)(report.report)
app.command("audit", cls=Command)(audit.audit)
app.command("discretize", cls=Command)(discretize.discretize)


#: Seconds an interrupted run has to end by itself (save its checkpoint, print its
#: line) before the watchdog ends it: SIGINT / SIGTERM end any run within 2 s.
INTERRUPT_GRACE = 1.2
#: Seconds the watchdog waits for the ended child to be gone (a child of several GB
#: takes the kernel a few tenths of a second to tear down; past this, init reaps it).
REAP_WAIT = 0.3
#: Environment variable: ``0`` runs without the watching process (see the module text).
WATCHDOG_ENV = "RETRO_LMI_WATCHDOG"


def main() -> None:
    """Entry point of the ``retro-lmi`` console script.

    SIGTERM is turned into :class:`Terminated` (a ``SystemExit`` with status
    ``128 + SIGTERM``) and SIGINT into ``KeyboardInterrupt``, so that interrupted long
    runs still write their checkpoint and end with one line saying how to resume (see
    :func:`_errors`); a second signal is ignored (the first one is being handled).

    The command runs in a forked child; this process is its watchdog
    (:class:`_Watchdog`): it passes the signals on, ends a run that has not ended
    :data:`INTERRUPT_GRACE` seconds after a signal or that is past its hard budget, and
    exits with the child's status. Without ``os.fork`` or with ``RETRO_LMI_WATCHDOG=0``
    the command runs in this process with a watchdog thread instead.
    """
    if hasattr(os, "fork") and os.environ.get(WATCHDOG_ENV, "1") != "0" and \
            threading.current_thread() is threading.main_thread():
        _supervise()  # returns in the child only
        _install_handlers(None)
    else:
        _install_handlers(_ThreadWatchdog(_process_start()))
    app()


def _install_handlers(fallback: _ThreadWatchdog | None) -> None:
    """SIGINT -> ``KeyboardInterrupt``, SIGTERM -> :class:`Terminated`, once each run
    (later signals are ignored: the watchdog ends a run that does not end in time)."""
    first: list[int] = []

    def handler(signum: int, frame: Any) -> None:
        if first:
            return
        first.append(signum)
        if fallback is not None:
            fallback.interrupted(signum)
        if signum == signal.SIGINT:
            raise KeyboardInterrupt
        raise Terminated(128 + signum)

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)


def _process_start() -> float:
    """``time.monotonic()`` at the start of this process (Linux: from ``/proc``, so that
    the interpreter's start-up counts against the budget), else now."""
    now = time.monotonic()
    try:
        with open("/proc/self/stat", encoding="ascii") as f:
            start_ticks = int(f.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime", encoding="ascii") as f:
            uptime = float(f.read().split()[0])
        age = uptime - start_ticks / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return now
    return now - age if 0.0 <= age < 120.0 else now


def _hard_stop(info: dict[str, Any], start: float) -> float:
    """When the watchdog ends a run past its budget: ``start + budget + max(0.1 budget,
    5 s)`` less :data:`~retro_lmi.cli.common.HARD_STOP_RESERVE` (``inf`` without a
    budget)."""
    budget = info.get("budget")
    if not isinstance(budget, int | float) or not budget > 0:
        return float("inf")
    return start + _common.hard_stop_seconds(float(budget))


def _say(line: str) -> None:
    """One line on stderr, after clearing a progress bar the ended run left behind."""
    try:
        if sys.stderr.isatty():
            sys.stderr.write("\r\x1b[2K\x1b[?25h")
        sys.stderr.write(line + "\n")
        sys.stderr.flush()
    except (OSError, ValueError):
        pass


class _ThreadWatchdog:
    """The watchdog in this process (no fork): a daemon thread that ends the run with
    ``os._exit`` past the hard budget or :data:`INTERRUPT_GRACE` seconds after a signal.
    It learns of a signal from ``signal.set_wakeup_fd`` (written by the C-level handler,
    also while the main thread is inside a C call), but runs only where the run
    releases the GIL."""

    def __init__(self, start: float) -> None:
        self.start = start
        self.signum: int | None = None
        self.signal_at = float("inf")
        self._wake_read, wake_write = os.pipe()
        os.set_blocking(wake_write, False)
        signal.set_wakeup_fd(wake_write)
        threading.Thread(target=self._watch, name="retro-lmi watchdog", daemon=True).start()

    def interrupted(self, signum: int) -> None:
        """The handler saw ``signum`` (the first signal of the run)."""
        if self.signum is None:
            self.signum, self.signal_at = signum, time.monotonic()

    def _watch(self) -> None:
        info = _common._RUN_INFO
        while True:
            ready, _, _ = select.select([self._wake_read], [], [], 0.1)
            if ready:
                for signum in os.read(self._wake_read, 512):
                    if signum in (signal.SIGINT, signal.SIGTERM):
                        self.interrupted(signum)
            now = time.monotonic()
            if self.signum is not None and now >= self.signal_at + INTERRUPT_GRACE:
                if not info.get("printed"):
                    _say(_common._interrupted_message(info))
                os._exit(128 + self.signum)
            if now >= _hard_stop(info, self.start):
                _say(_common._budget_message(info, now - self.start))
                os._exit(EXIT_UNDECIDED)


def _supervise() -> None:
    """Fork: the child returns (and runs the command); this process watches it and
    never returns (``os._exit`` with the child's status)."""
    start = _process_start()
    parent = os.getpid()
    read_end, write_end = os.pipe()
    for stream in (sys.stdout, sys.stderr):
        stream.flush()
    with warnings.catch_warnings():
        # Python >= 3.12 warns on fork with threads running: here only BLAS's idle
        # pool, which re-creates itself in the child (pthread_atfork)
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:
        os.close(read_end)
        os.set_blocking(write_end, False)
        _common._SUPERVISOR_FD = write_end
        _die_with_parent(parent)
        return
    os.close(write_end)
    watchdog = _Watchdog(pid, read_end, start)
    try:
        code = watchdog.run()
    except BaseException:  # noqa: BLE001 - never leave the run behind unwatched
        watchdog.kill()
        code = EXIT_INTERNAL
    os._exit(code)


def _die_with_parent(parent: int) -> None:
    """The child dies with the watchdog (Linux ``PR_SET_PDEATHSIG``): a watchdog killed
    by SIGKILL leaves no run behind."""
    if sys.platform.startswith("linux"):
        try:
            import ctypes

            ctypes.CDLL(None, use_errno=True).prctl(1, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the watchdog was gone before prctl
        os._exit(128 + signal.SIGKILL)


def _descendants(pid: int) -> list[int]:
    """Every process below ``pid`` (Linux ``/proc``; none elsewhere)."""
    children: dict[int, list[int]] = {}
    try:
        entries = os.listdir("/proc")
    except OSError:
        return []
    for entry in entries:
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
        except (OSError, ValueError, IndexError):
            continue
        children.setdefault(ppid, []).append(int(entry))
    out, todo = [], [pid]
    while todo:
        for child in children.get(todo.pop(), []):
            out.append(child)
            todo.append(child)
    return out


class _Watchdog:
    """The ``retro-lmi`` process while its command runs in the child ``pid``.

    It reads the child's notes (:func:`retro_lmi.cli.common._tell_watchdog`: the command
    that resumes the run, the checkpoint, the hard budget) from ``notes``, passes
    SIGINT / SIGTERM on, and ends the child (and its worker processes) when it has not
    ended :data:`INTERRUPT_GRACE` seconds after the first signal (at once after a
    second one), or when the hard budget is past.
    """

    def __init__(self, pid: int, notes: int, start: float) -> None:
        self.pid, self.notes, self.start = pid, notes, start
        self.info: dict[str, Any] = {"again": shlex.join(["retro-lmi",
                                                                  *sys.argv[1:]])}
        self.signals: list[int] = []
        self.signum: int | None = None
        self.signal_at = float("inf")
        self._buffer = b""

    def run(self) -> int:
        """Watch until the child ends; return the exit status to end with."""
        wake_read, wake_write = os.pipe()
        for fd in (wake_read, wake_write):
            os.set_blocking(fd, False)
        signal.set_wakeup_fd(wake_write)
        signal.signal(signal.SIGCHLD, lambda signum, frame: None)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda signum, frame: self.signals.append(signum))
        watched = [self.notes, wake_read]
        while True:
            status = self._reaped(os.WNOHANG)
            if status is not None:
                return status
            now = time.monotonic()
            stop = min(self.signal_at + INTERRUPT_GRACE, _hard_stop(self.info, self.start))
            ready, _, _ = select.select(watched, [], [], min(max(stop - now, 0.0), 0.5))
            if self.notes in ready and not self._read_notes():
                watched.remove(self.notes)
            if wake_read in ready:
                try:
                    os.read(wake_read, 512)
                except BlockingIOError:
                    pass
            code = self._decide(time.monotonic())
            if code is not None:
                return code

    def _decide(self, now: float) -> int | None:
        """Pass new signals on; the status to end with when the child must be ended."""
        while self.signals:
            signum = self.signals.pop(0)
            if self.signum is None:
                self.signum, self.signal_at = signum, now
                try:
                    os.kill(self.pid, signum)
                except ProcessLookupError:
                    pass
            else:  # a second signal: end it now
                self.signal_at = -float("inf")
        if self.signum is not None and now >= self.signal_at + INTERRUPT_GRACE:
            status = self._end()
            if status is not None:  # it ended by itself meanwhile
                return status
            # the child may have said "printed" after the last select (a loaded
            # machine): read what is in the pipe before deciding to print the line
            self._read_notes()
            if not self.info.get("printed"):
                _say(_common._interrupted_message(self.info))
            return 128 + self.signum
        if now >= _hard_stop(self.info, self.start):
            status = self._end()
            if status is not None:
                return status
            _say(_common._budget_message(self.info, now - self.start))
            return EXIT_UNDECIDED
        return None

    def _read_notes(self) -> bool:
        """Read the child's notes; False at the end of the pipe."""
        try:
            data = os.read(self.notes, 65536)
        except BlockingIOError:
            return True
        if not data:
            return False
        self._buffer += data
        *lines, self._buffer = self._buffer.split(b"\n")
        for line in lines:
            try:
                fields = json.loads(line)
            except ValueError:
                continue
            if isinstance(fields, dict):
                self.info.update(fields)
        return True

    def _reaped(self, flags: int) -> int | None:
        """The child's exit status as the shell reports it (``128 + N`` for signal N),
        None while it runs."""
        try:
            pid, status = os.waitpid(self.pid, flags)
        except ChildProcessError:
            return EXIT_INTERNAL
        if pid == 0:
            return None
        code = os.waitstatus_to_exitcode(status)
        return 128 - code if code < 0 else code

    def _end(self) -> int | None:
        """End the child; its own status if it ended by itself first (else None)."""
        status = self._reaped(os.WNOHANG)
        if status is not None:
            return status
        self.kill()
        until = time.monotonic() + REAP_WAIT
        while self._reaped(os.WNOHANG) is None and time.monotonic() < until:
            time.sleep(0.01)
        self._remove_temporaries()
        return None

    def kill(self) -> None:
        """SIGKILL the child and every process below it (frozen first, so that none is
        started meanwhile)."""
        tree = [self.pid, *_descendants(self.pid)]
        for sig in (signal.SIGSTOP, signal.SIGKILL):
            if sig == signal.SIGKILL:
                tree += [p for p in _descendants(self.pid) if p not in tree]
            for p in tree:
                try:
                    os.kill(p, sig)
                except (ProcessLookupError, PermissionError):
                    pass

    def _remove_temporaries(self) -> None:
        """Remove the hidden temporary file an ended write of the checkpoint left
        (:func:`retro_lmi.io.write_atomic`: ``.NAME.XXXXXXXX<suffix>`` beside it)."""
        checkpoint = self.info.get("checkpoint")
        if not checkpoint:
            return
        target = Path(checkpoint)
        pattern = re.compile(r"\." + re.escape(target.name) + r"\.[a-z0-9_]{8}")
        try:
            for path in target.parent.iterdir():
                if pattern.match(path.name):
                    path.unlink(missing_ok=True)
        except OSError:
            pass
