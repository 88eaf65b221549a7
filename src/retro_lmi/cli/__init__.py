"""The ``retro-lmi`` command line.

Exit status, every command:

* 0 (:data:`EXIT_OK`) yes: Assumption 1 holds, the gains are verified, the file is written;
* 1 (:data:`EXIT_NEGATIVE`) no: Assumption 1 fails, a design is not stable where it
  promised, a solver found no answer that passes the re-check;
* 2 (:data:`EXIT_BAD_INPUT`) bad input: one line ``retro-lmi: error: ...`` naming the
  thing. Only retro_lmi's own exceptions (:mod:`retro_lmi.exceptions`) and file errors
  (``OSError``) are bad input;
* 3 (:data:`EXIT_UNDECIDED`) undecided: the arithmetic or the budget could not decide;
  the output says why and what to try;
* 4 (:data:`EXIT_INTERNAL`) internal error, a bug: one line naming the exception
  (``--debug`` prints the traceback). A plain ``ValueError``, ``LinAlgError``,
  ``IndexError`` and any other exception not raised on purpose is one;
* 130 / 143: interrupted (Ctrl-C / SIGTERM): one line saying what was saved and how to
  resume.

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

from typing import Any

from . import audit, check, design, examples, grid, isolate, report, simulate, verify
from .common import (  # noqa: F401 - re-exported for scripts and tests
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_NEGATIVE,
    EXIT_OF_VERDICT,
    EXIT_OK,
    EXIT_UNDECIDED,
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
app.command()(check.check)
app.command()(design.design)
app.command()(verify.verify)
app.command()(simulate.simulate)
app.command()(isolate.isolate)
app.command()(grid.grid)
app.command("examples")(examples.examples_cmd)
app.command("report")(report.report)
app.command("audit")(audit.audit)


def main() -> None:
    """Entry point of the ``retro-lmi`` console script.

    SIGTERM is turned into :class:`Terminated` (a ``SystemExit`` with status
    ``128 + SIGTERM``), so that interrupted long runs still write their checkpoint and
    end with one line saying how to resume (see :func:`_errors`).
    """
    import signal

    def _term(signum: int, frame: Any) -> None:
        raise Terminated(128 + signum)

    signal.signal(signal.SIGTERM, _term)
    app()
