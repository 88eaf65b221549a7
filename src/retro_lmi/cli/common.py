"""What every ``retro-lmi`` command shares: the Typer app, the exit statuses, the one
exception-to-status map (:func:`_errors`), loading a system, progress, JSON output and the
option checks. The commands live in the other modules of :mod:`retro_lmi.cli` (one per
command), which all import this module (and it imports none of them);
:mod:`retro_lmi.cli` registers them on :data:`app`.

Exit status, every command:

* 0 (:data:`EXIT_OK`) yes: Assumption 1 holds, the gains are verified, the file is written;
* 1 (:data:`EXIT_NEGATIVE`) no: Assumption 1 fails, a design is not stable where it
  promised, a solver found no answer that passes the re-check;
* 2 (:data:`EXIT_BAD_INPUT`) bad input: one line ``retro-lmi: error: ...`` naming the
  thing. Only retro_lmi's own exceptions (:mod:`retro_lmi.exceptions`) and file errors
  (``OSError``) are bad input, and click's usage errors (:func:`_usage_errors`);
* 3 (:data:`EXIT_UNDECIDED`) undecided: the arithmetic or the budget could not decide;
  the output says why and what to try;
* 4 (:data:`EXIT_INTERNAL`) internal error, a bug: one line naming the exception
  (``--debug`` prints the traceback);
* 130 / 143: interrupted (Ctrl-C / SIGTERM): one line saying what was saved and how to
  resume.
"""

from __future__ import annotations

import inspect
import json
import math
import re
import shlex
import sys
import traceback
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import TYPE_CHECKING, Annotated, Any, NoReturn, TypeVar

import typer
from typer.core import TyperCommand, TyperGroup

from .. import io as rio
from ..exceptions import (
    InvalidOptionError,
    RetroLMIError,
    SolverError,
    UndecidedError,
    VerificationError,
)
from ..numerics import FAILS, HOLDS, UNDECIDED_TEXT, input_magnitude_problem
from ..options import one_of
from ..system import Network

if TYPE_CHECKING:
    pass

try:  # typer >= 0.2x runs on its own copy of click
    from typer._click import core as _click_core
    from typer._click import exceptions as _click_exceptions
    from typer._click.globals import get_current_context as _current_context
except ImportError:  # pragma: no cover - older typer runs on click itself
    from click import core as _click_core  # type: ignore[no-redef]
    from click import exceptions as _click_exceptions  # type: ignore[no-redef]
    from click.globals import get_current_context as _current_context  # type: ignore[no-redef]

# ------------------------------------------------- the command line as click users expect
#: click's metavars of the value types (flags take no value): ``--t-end FLOAT``.
_METAVARS = {"str": "TEXT", "int": "INTEGER", "float": "FLOAT", "Path": "PATH"}
_REST_ROLE = re.compile(r":[a-z]+(?::[a-z]+)?:`(~?)([^`]+)`")


def _plain_text(text: str | None) -> str | None:
    """Help text without reST markup: a role (``:func:`` and the like) and double
    backticks dropped (a role's ``~a.b.c`` as ``c``), single backticks as quotes.

    >>> _plain_text("See :func:`~retro_lmi.check`, ``--method search`` and `x y`.")
    "See check, --method search and 'x y'."
    """
    if not text:
        return text
    text = _REST_ROLE.sub(lambda m: m.group(2).rsplit(".", 1)[-1] if m.group(1)
                          else m.group(2), text)
    text = re.sub(r"``([^`]+)``", r"\1", text)
    return re.sub(r"`([^`]+)`", r"'\1'", text)


def _plain_help(command: Any) -> None:
    """Plain help for ``command`` and its parameters: no reST markup, click's metavars
    (``SYSTEM``, ``FLOAT``, ``TEXT``...) instead of typer's type tags (``<float>``), and
    the first paragraph as the short help of the command list."""
    command.help = _plain_text(command.help)
    if command.short_help is None and command.help:
        first = inspect.cleandoc(command.help).split("\n\n")[0]
        command.short_help = " ".join(first.split())
    for param in command.params:
        param.help = _plain_text(getattr(param, "help", None))
        if param.metavar is not None:
            continue
        if param.param_type_name == "argument":
            param.metavar = (param.name or "").upper()
        elif not getattr(param, "is_flag", False) and hasattr(param, "bare_type"):
            bare = re.sub(r"^list\[(.*)\]$", r"\1", param.bare_type())
            param.metavar = _METAVARS.get(bare, bare.upper())


def _format_params(command: Any, ctx: Any, formatter: Any) -> None:
    """The Arguments and Options sections: an argument as its metavar alone (typer's
    record adds its type tag)."""
    sections: dict[str, list[tuple[str, str]]] = {"Arguments": [], "Options": []}
    for param in command.get_params(ctx):
        record = param.get_help_record(ctx)
        if record is None:
            continue
        if param.param_type_name == "argument":
            sections["Arguments"].append((param.metavar or param.name or "", record[1]))
        else:
            sections["Options"].append(record)
    for title, rows in sections.items():
        if rows:
            with formatter.section(title):
                formatter.write_dl(rows)


class Command(TyperCommand):
    """A ``retro-lmi`` command with click's help: ``Usage: retro-lmi check [OPTIONS]
    [SYSTEM]``, metavars instead of type tags, plain sentences (:func:`_plain_help`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _plain_help(self)

    def collect_usage_pieces(self, ctx: Any) -> list[str]:
        pieces = [self.options_metavar] if self.options_metavar else []
        for param in self.get_params(ctx):
            if param.param_type_name == "argument":
                name = (param.metavar or "") + ("..." if param.nargs != 1 else "")
                pieces.append(name if param.required else f"[{name}]")
        return pieces

    def format_options(self, ctx: Any, formatter: Any) -> None:
        _format_params(self, ctx, formatter)

    def make_context(self, info_name: str | None, args: list[str], parent: Any = None,
                     **extra: Any) -> Any:
        with _usage_errors([*_command_names(parent), info_name or self.name or ""]):
            return super().make_context(info_name, args, parent, **extra)


def _global_options(args: list[str]) -> list[str]:
    """``--debug`` anywhere before ``--`` moved in front of the command: a global option
    (the root's), accepted before or after the command name.

    >>> _global_options(["check", "--debug", "x.json", "--", "--debug"])
    ['--debug', 'check', 'x.json', '--', '--debug']
    """
    end = args.index("--") if "--" in args else len(args)
    head = [a for a in args[:end] if a != "--debug"]
    return args if len(head) == end else ["--debug", *head, *args[end:]]


def _command_names(ctx: Any) -> list[str]:
    """The command names below the root of ``ctx`` (``["simulate"]``)."""
    names: list[str] = []
    while ctx is not None and ctx.parent is not None:
        names.insert(0, ctx.info_name or "")
        ctx = ctx.parent
    return names


@contextmanager
def _usage_errors(names: list[str] | None = None) -> Iterator[None]:
    """click's usage errors (unknown option, missing argument, bad value) as the one line
    ``retro-lmi: error: ...`` and exit status 2, naming the help to read: that of the
    error's command, else of ``names``. The help that ``no_args_is_help`` shows passes
    through."""
    try:
        yield
    except _click_exceptions.ClickException as exc:
        if type(exc).__name__ == "NoArgsIsHelpError":
            raise
        message = " ".join(exc.format_message().split()).rstrip(".")
        if message[:2].istitle():  # "No such option" -> "no such option", not "UTF-8"
            message = message[0].lower() + message[1:]
        ctx = getattr(exc, "ctx", None)
        where = _command_names(ctx) if ctx is not None else names or []
        _fail(f"{message} (see: {shlex.join(['retro-lmi', *where, '--help'])})")


class Group(TyperGroup):
    """The ``retro-lmi`` command group: click's help (as :class:`Command`), global
    options anywhere (:func:`_global_options`) and usage errors in one line
    (:func:`_usage_errors`), in-process (``CliRunner``) as from the console script."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        _plain_help(self)

    def format_options(self, ctx: Any, formatter: Any) -> None:
        _format_params(self, ctx, formatter)
        self.format_commands(ctx, formatter)

    def make_context(self, info_name: str | None, args: list[str], parent: Any = None,
                     **extra: Any) -> Any:
        if parent is None:  # "retro-lmi", also as python -m retro_lmi and in CliRunner
            info_name, args = "retro-lmi", _global_options(list(args))
        with _usage_errors():
            return super().make_context(info_name, args, parent, **extra)

    def invoke(self, ctx: Any) -> Any:
        with _usage_errors():
            return super().invoke(ctx)


app = typer.Typer(
    cls=Group,
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Disconnection-aware attack detection: Assumption 1 checks and observer designs.\n\n"
         "Exit status: 0 yes, 1 no, 2 bad input, 3 undecided, 4 internal error (a bug; "
         "--debug prints the traceback).",
)

#: Yes: holds, verified, written.
EXIT_OK = 0
#: No: fails, not stable where it promised, no verified solver answer.
EXIT_NEGATIVE = 1
#: Bad input: one line naming the thing, no traceback.
EXIT_BAD_INPUT = 2
#: Undecided: the reason and what to try.
EXIT_UNDECIDED = 3
#: Internal error (a bug): one line, the traceback with ``--debug``.
EXIT_INTERNAL = 4
#: Exit status of each verdict (``check``: holds / fails / undecided; ``verify``:
#: verified / fails / undecided).
EXIT_OF_VERDICT = {HOLDS: EXIT_OK, "verified": EXIT_OK, FAILS: EXIT_NEGATIVE,
                   UNDECIDED_TEXT: EXIT_UNDECIDED}
#: Failures that are a negative answer (exit status 1): checked before BAD_INPUT.
FAILED: tuple[type[Exception], ...] = (SolverError, VerificationError)
#: The user's errors (exit status 2): retro_lmi's own exceptions and file errors. A plain
#: ``ValueError`` (``LinAlgError``, broadcasting) is a bug, not bad input.
BAD_INPUT: tuple[type[Exception], ...] = (RetroLMIError, OSError)


class Terminated(SystemExit):
    """SIGTERM, raised by the handler :func:`main` installs (status ``128 + SIGTERM``),
    so that ``finally`` blocks run (checkpoints are saved)."""


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else ""


def _fail(message: str) -> NoReturn:
    """One line ``retro-lmi: error: MESSAGE`` on stderr, exit status 2."""
    typer.echo(f"retro-lmi: error: {message}", err=True)
    raise typer.Exit(EXIT_BAD_INPUT)


_T = TypeVar("_T", bound=str)


def _one_of(flag: str, value: str, allowed: tuple[_T, ...]) -> _T:
    """The flag's value typed as its option's ``Literal`` alias; exit 2 (one line
    ``FLAG 'VALUE': use A, B or C``) when it is not one of ``allowed``."""
    try:
        return one_of(flag, value, allowed)
    except InvalidOptionError as exc:
        _fail(str(exc))


def _debug() -> bool:
    """``--debug`` was given (anywhere: :func:`_global_options` hands it to the root)."""
    ctx = _current_context(silent=True)
    return bool(ctx is not None and ctx.find_root().params.get("debug"))


def _internal_error(exc: BaseException) -> NoReturn:
    what = type(exc).__name__ + (f": {_first_line(exc)}" if _first_line(exc) else "")
    if _debug():
        typer.echo("".join(traceback.format_exception(exc)).rstrip("\n"), err=True)
        typer.echo(f"retro-lmi: internal error: {what} (a bug; please report it with "
                   "the traceback above)", err=True)
    else:
        typer.echo(f"retro-lmi: internal error: {what} (a bug; rerun with --debug for "
                   "the traceback)", err=True)
    raise typer.Exit(EXIT_INTERNAL)


def _command_line(ctx: Any) -> str:
    """The current command as it could be typed again (the options given, not the
    defaults)."""
    ParameterSource = _click_core.ParameterSource

    words = ["retro-lmi", ctx.info_name or ctx.command.name or ""]
    args: list[str] = []
    for param in ctx.command.params:
        name = param.name or ""
        value = ctx.params.get(name)
        if ctx.get_parameter_source(name) in (None, ParameterSource.DEFAULT) or value is None:
            continue
        if getattr(param, "param_type_name", "") == "argument":
            args += [str(v) for v in value] if isinstance(value, list | tuple) else [str(value)]
            continue
        flag = max(param.opts, key=len)
        if getattr(param, "is_flag", False):
            if value:
                words.append(flag)
            elif param.secondary_opts:
                words.append(param.secondary_opts[0])
        elif isinstance(value, list | tuple):
            for v in value:
                words += [flag, str(v)]
        else:
            words += [flag, str(value)]
    return shlex.join(words[:2] + args + words[2:])


# ------------------------------------------------------------ the run, for the watchdog
#: What the watchdog (:func:`retro_lmi.cli.main`) needs to end the run itself with the
#: right line: ``again`` (the command that resumes or reruns it), ``checkpoint`` (its
#: path, or None), ``resumable`` (the command has ``--checkpoint``), ``budget`` (the
#: hard budget in seconds, or None) and ``printed`` (the interrupted line was printed).
_RUN_INFO: dict[str, Any] = {}
#: Write end of the pipe to the supervising parent process (None: not supervised).
_SUPERVISOR_FD: int | None = None


def _tell_watchdog(**fields: Any) -> None:
    """Record ``fields`` in :data:`_RUN_INFO` and send them (one JSON line) to the
    supervising process, if any. Never blocks and never fails: a parent that is gone
    is the watchdog's own concern."""
    import os

    _RUN_INFO.update(fields)
    if _SUPERVISOR_FD is not None:
        try:
            os.write(_SUPERVISOR_FD, (json.dumps(fields, default=str) + "\n").encode())
        except OSError:  # a full pipe (BlockingIOError) or a parent that is gone
            pass


def _note_command(ctx: Any) -> None:
    """Tell the watchdog how to resume the command of ``ctx`` (once per context)."""
    if ctx is None or _RUN_INFO.get("_ctx") == id(ctx) or ctx.command is None:
        return
    params = ctx.params
    checkpoint = params.get("checkpoint")
    _RUN_INFO["_ctx"] = id(ctx)
    try:
        again = _command_line(ctx)
    except Exception:  # noqa: BLE001 - the watchdog then names the command as typed
        again = shlex.join(["retro-lmi", *sys.argv[1:]])
    _tell_watchdog(again=again, checkpoint=None if checkpoint is None else str(checkpoint),
                   resumable="checkpoint" in params)


def _hard_budget(budget: float | None) -> None:
    """Arm the watchdog's last-resort stop of the run for ``--budget`` seconds.

    The library keeps its budget itself (every solver call gets a time limit); the
    watchdog ends a run that is still inside a long C call (a solver's setup, a big
    sparse operation) at ``budget + max(10 %, 5 s)`` after the process started, with
    exit status 3 (undecided) and one line (:func:`_budget_message`).
    """
    if budget is not None and math.isfinite(budget) and budget > 0:
        _tell_watchdog(budget=float(budget))


#: Seconds the watchdog keeps back from the hard budget for ending the run (the kill,
#: the last line, the process exit).
HARD_STOP_RESERVE = 1.0


def hard_stop_seconds(budget: float) -> float:
    """Seconds after the process started at which the watchdog ends a run of
    ``--budget budget``: ``budget + max(0.1 budget, 5 s)`` (the most a run may take)
    less :data:`HARD_STOP_RESERVE`.

    Examples
    --------
    >>> hard_stop_seconds(5.0), hard_stop_seconds(100.0)
    (9.0, 109.0)
    """
    return budget + max(0.1 * budget, 5.0) - HARD_STOP_RESERVE


def _interrupted_message(info: dict[str, Any]) -> str:
    """The one line of an interrupted run: what was saved and how to resume.

    >>> print(_interrupted_message({"again": "retro-lmi x"}))
    retro-lmi: interrupted; nothing was written; rerun with: retro-lmi x
    """
    checkpoint = info.get("checkpoint")
    again = info.get("again") or "retro-lmi"
    if checkpoint is not None and Path(checkpoint).is_file():
        msg = f"interrupted; progress saved in {checkpoint}; resume with: {again}"
    elif info.get("resumable"):
        msg = (f"interrupted; nothing was saved; rerun with --checkpoint FILE to make it "
               f"resumable: {again}")
    else:
        msg = f"interrupted; nothing was written; rerun with: {again}"
    return f"retro-lmi: {msg}"


def _budget_message(info: dict[str, Any], seconds: float) -> str:
    """The one line of a run the watchdog stopped at its hard budget (exit status 3).

    >>> _budget_message({"budget": 5.0, "again": "retro-lmi x"}, 9.5)[:66]
    'retro-lmi: undecided: the budget of 5 s ran out inside a solver ca'
    """
    checkpoint = info.get("checkpoint")
    again = info.get("again") or "retro-lmi"
    head = (f"retro-lmi: undecided: the budget of {info.get('budget', math.nan):g} s ran "
            f"out inside a solver call (stopped after {seconds:.3g} s); rerun with a larger "
            "--budget")
    if checkpoint is not None and Path(checkpoint).is_file():
        return f"{head} to resume from {checkpoint}: {again}"
    if info.get("resumable"):
        return f"{head}, and --checkpoint FILE to make it resumable: {again}"
    return f"{head}: {again}"


def _interrupted(exc: BaseException) -> NoReturn:
    """One line: what was saved and the command that resumes (or reruns) the run."""
    import signal

    code = exc.code if isinstance(exc, Terminated) and isinstance(exc.code, int) else (
        128 + signal.SIGINT)
    ctx = _current_context(silent=True)
    params = ctx.params if ctx is not None else {}
    checkpoint = params.get("checkpoint")
    info = {"again": _command_line(ctx) if ctx is not None else "retro-lmi",
            "checkpoint": checkpoint, "resumable": "checkpoint" in params}
    _tell_watchdog(printed=True)  # the watchdog must not print it a second time
    typer.echo(_interrupted_message(info), err=True)
    raise typer.Exit(code)


@contextmanager
def _errors() -> Iterator[None]:
    """The one map from exceptions to exit statuses, used by every command.

    Use as a decorator under ``@app.command()`` or as a ``with`` block (nesting is
    harmless: the innermost block decides):

    * :data:`FAILED` (``SolverError``, ``VerificationError``): one line, exit 1;
    * ``UndecidedError``: one line (why, and what to try), exit 3;
    * :data:`BAD_INPUT` (retro_lmi's own exceptions, ``OSError``): one line, exit 2;
    * ``KeyboardInterrupt`` / :class:`Terminated`: one line saying what was saved and
      the command to resume, exit 130 / 143;
    * anything else is a bug: one line ``retro-lmi: internal error: TYPE: MESSAGE``,
      exit 4 (with ``--debug``, the traceback first).

    ``typer.Exit`` and click's own usage errors pass through unchanged. On entry it
    tells the watchdog how to resume the command (:func:`_note_command`).
    """
    _note_command(_current_context(silent=True))
    try:
        yield
    except (typer.Exit, typer.Abort, _click_exceptions.ClickException):
        raise
    except FAILED as exc:
        typer.echo(f"retro-lmi: error: {_flag_words(_first_line(exc)) or type(exc).__name__}",
                   err=True)
        raise typer.Exit(EXIT_NEGATIVE) from None
    except UndecidedError as exc:
        typer.echo("retro-lmi: undecided: "
                   f"{_flag_words(_first_line(exc)) or type(exc).__name__}", err=True)
        raise typer.Exit(EXIT_UNDECIDED) from None
    except BAD_INPUT as exc:
        named = getattr(exc, "named", None)  # a SettingError: its parameters as flags
        _fail((named(SETTING_FLAGS) if callable(named) else _flag_words(_first_line(exc)))
              or type(exc).__name__)
    except (KeyboardInterrupt, Terminated) as exc:
        _interrupted(exc)
    except Exception as exc:  # noqa: BLE001 - everything else is a bug: exit 4
        _internal_error(exc)


#: The flag of each library parameter that messages name: the run settings
#: (:class:`retro_lmi.timedomain.RunSettings` fields, and the run functions' parameters),
#: how a :class:`~retro_lmi.timedomain.settings.SettingError` is worded on the command
#: line, and the other functions' parameters, written ``name=VALUE`` in library
#: messages and notes (:func:`_flag_words`). The one place where parameter names become
#: flags.
SETTING_FLAGS: dict[str, str] = {
    "t_end": "--t-end", "dt": "--dt", "noise": "--noise", "seed": "--seed",
    "threshold": "--threshold", "far": "--far", "runs": "--runs",
    "calibration_seconds": "--calibration-seconds", "test": "--test",
    "events": "--disconnect/--reconnect", "auto_disconnect": "--auto-disconnect",
    "restore_after": "--restore-after", "x0": "--x0", "e0": "--e0",
    "arm_after": "--arm-after", "gamma": "--gamma", "after_cut": "--after-cut",
    "roc": "--roc", "roc_horizon": "--roc-horizon", "attacks": "--attack",
    "attack": "--attack", "designs": "--design",
    # check, verify, design, report, audit
    "method": "--method", "budget": "--budget", "budget_s": "--budget",
    "naive_budget_s": "--naive-budget", "figure_budget_s": "--figure-budget",
    "jobs": "--jobs", "max_memory": "--max-memory", "backend": "--backend",
    "scheduler": "--scheduler", "checkpoint": "--checkpoint",
    "certificate": "--certificate", "first_failure": "--first-failure",
    "max_subsets": "--max-subsets", "margin": "--margin", "decay": "--decay",
    "max_decay": "--max-decay", "max_gain": "--max-gain", "region": "--region",
    "subsets": "--subsets", "max_subsystems": "--max-subsystems",
    "noise_cov": "--noise-cov", "form": "--form",
    # grid
    "root": "--root", "dg_buses": "--dg-buses", "dg_params": "--dg-params",
    "dg_from_sgen": "--dg-from-sgen", "connections": "--connections", "tau_s": "--tau",
    "model": "--model", "asymmetric": "--asymmetric",
}

_FLAG_WORD = re.compile(
    r"(?<![\w.])(" + "|".join(sorted(map(re.escape, SETTING_FLAGS), key=len, reverse=True))
    + r")=('[^']*'|\"[^\"]*\"|[^\s,;:)\]]*[^\s,;:)\].])?")


def _flag_words(text: str) -> str:
    """A library message as the command line says it: each ``name=VALUE`` of a
    parameter in :data:`SETTING_FLAGS` becomes ``--flag VALUE`` (a quoted value as a
    shell would need it; ``name=`` and ``name=True`` become ``--flag``). Everything
    else is unchanged.

    Examples
    --------
    >>> _flag_words("rerun with budget=600, or use method='certificate'")
    'rerun with --budget 600, or use --method certificate'
    >>> _flag_words("give the DGs once: dg_buses= or dg_from_sgen=True")
    'give the DGs once: --dg-buses or --dg-from-sgen'
    >>> _flag_words("rerun with checkpoint='my run.json' and budget=")
    "rerun with --checkpoint 'my run.json' and --budget"
    """
    def flag(m: re.Match[str]) -> str:
        name, value = m.group(1), m.group(2)
        if value is None or value == "True":
            return SETTING_FLAGS[name]
        if value[:1] in "'\"" and len(value) >= 2:
            value = shlex.quote(value[1:-1])  # as typed in a shell: 'my file.json'
        return f"{SETTING_FLAGS[name]} {value}"

    return _FLAG_WORD.sub(flag, text)


#: The former name of :func:`_errors` (same mapping).
_bad_input = _errors


def version_line() -> str:
    """``retro-lmi VERSION``: the installed distribution's version (its metadata), else
    the package's ``__version__``."""
    from importlib import metadata

    try:
        version = metadata.version("retro_lmi")
    except metadata.PackageNotFoundError:  # pragma: no cover - run from a source tree
        from ..version import __version__ as version
    return f"retro-lmi {version}"


def _show_version(value: bool) -> None:
    if value:
        typer.echo(version_line())
        raise typer.Exit(EXIT_OK)


@app.callback()
def _root(
    debug: Annotated[bool, typer.Option("--debug", help="On an internal error (exit "
                                        "status 4), print the traceback. Accepted "
                                        "anywhere on the command line.")] = False,
    version: Annotated[bool, typer.Option("--version", callback=_show_version,
                                          is_eager=True, help="Print the version and "
                                          "exit.")] = False,
) -> None:
    """Disconnection-aware attack detection: Assumption 1 checks and observer designs.

    Exit status: 0 yes, 1 no, 2 bad input, 3 undecided, 4 internal error (a bug).
    """


def _load_system(system: Path | None, example: str | None) -> Network:
    if (system is None) == (example is None):
        _fail("give either SYSTEM.json or --example NAME "
              f"(bundled: {', '.join(rio.example_names())})")
    with _bad_input():
        if example is not None:
            return rio.load_example(example)
        assert system is not None
        return rio.read_system(system)
    raise AssertionError("unreachable")


def _human(x: float) -> str:
    """A rate or a count for people: two significant digits and k / M / G.

    >>> [_human(v) for v in (0.25, 7, 42.7, 999.7, 1234.5678, 98765, 2.5e6)]
    ['0.25', '7.0', '43', '1.0k', '1.2k', '99k', '2.5M']
    """
    r = float(f"{x:.2g}")
    for unit, scale in (("G", 1e9), ("M", 1e6), ("k", 1e3)):
        if abs(r) >= scale:
            v = r / scale
            return f"{v:.1f}{unit}" if abs(v) < 10 else f"{v:.0f}{unit}"
    if abs(r) < 1:
        return f"{r:.2g}"
    return f"{r:.1f}" if abs(r) < 10 else f"{r:.0f}"


def _progress_columns() -> list[Any]:
    """Columns of the CLI progress bars: description, bar, ``done/total`` (total when
    known), the rate rounded (``1.2k/s``), elapsed time and ETA (when the total is
    known)."""
    from rich.progress import (
        BarColumn,
        ProgressColumn,
        SpinnerColumn,
        Task,
        TextColumn,
        TimeElapsedColumn,
        TimeRemainingColumn,
    )
    from rich.text import Text

    class Count(ProgressColumn):
        def render(self, task: Task) -> Text:
            done = f"{int(task.completed):,}"
            if task.total is not None:
                done += f"/{int(task.total):,}"
            return Text(done, style="progress.download")

    class Rate(ProgressColumn):
        def render(self, task: Task) -> Text:
            speed = task.finished_speed or task.speed
            return Text("" if speed is None else f"{_human(speed)}/s",
                        style="progress.data.speed")

    return [SpinnerColumn(), TextColumn("{task.description}"), BarColumn(), Count(),
            Rate(), TimeElapsedColumn(), TextColumn("ETA"), TimeRemainingColumn()]


class _Bar:
    """A running progress bar: ``bar(n)`` advances it by ``n``; ``bar.set_total(t)``
    gives the total once it is known (then the bar shows ``done/total`` and an ETA)."""

    def __init__(self, progress: Any, task: Any) -> None:
        self._progress, self._task = progress, task

    def __call__(self, n: int) -> None:
        self._progress.advance(self._task, n)

    def set_total(self, total: int) -> None:
        self._progress.update(self._task, total=total)


@contextmanager
def _progress(enabled: bool, description: str, total: int | None = None
              ) -> Iterator[_Bar | None]:
    """A rich progress bar on stderr (see :func:`_progress_columns`); None when
    disabled or when stderr is not a terminal."""
    if not enabled or not sys.stderr.isatty():
        yield None
        return
    from rich.console import Console
    from rich.progress import Progress

    console = Console(stderr=True)
    with Progress(*_progress_columns(), console=console, transient=True) as prog:
        yield _Bar(prog, prog.add_task(description, total=total))


def _print_json(obj: Any) -> None:
    typer.echo(json.dumps(obj, indent=1, allow_nan=False))


def _fmt_subset(s: list[str] | None, *, most: int = 10) -> str:
    """``{s1, s2}``; a sub-network of more than ``most`` members is shortened (the JSON
    output lists every member).

    >>> _fmt_subset([f"s{k}" for k in range(1, 64)])
    '{s1, s2, s3, s4, s5, ..., s63} (63 subsystems)'
    """
    if not s:
        return "none"
    if len(s) <= most:
        return "{" + ", ".join(s) + "}"
    return "{" + ", ".join(s[:5]) + f", ..., {s[-1]}}} ({len(s)} subsystems)"


SystemArg = Annotated[Path | None, typer.Argument(help="System file (retro-lmi/system@1 JSON).",
                                                   show_default=False)]
ExampleOpt = Annotated[str | None, typer.Option("--example", help="Use a bundled example "
                                                "system by name instead of a file.")]
JsonOpt = Annotated[bool, typer.Option("--json", help="Print one JSON object on stdout.")]
QuietOpt = Annotated[bool, typer.Option("--quiet", "-q", help="No progress output.")]


def _check_parallel(jobs: int, backend: str, scheduler: str | None) -> None:
    """``--jobs``, ``--backend``, ``--scheduler``: values and combinations."""
    if jobs < 1:
        _fail(f"--jobs {jobs}: must be >= 1")
    if backend not in ("auto", "serial", "processes", "dask"):
        _fail(f"--backend {backend!r}: use auto, serial, processes or dask")
    if scheduler is not None and backend not in ("auto", "dask"):
        _fail(f"--scheduler needs --backend dask (or auto), not --backend {backend}")
    if backend == "serial" and jobs > 1:
        _fail(f"--jobs {jobs} does not apply with --backend serial (one process); "
              "drop one of them")


def _check_output(path: Path | None, flag: str) -> None:
    """An output file named by ``flag``: its folder must exist (no silent mkdir), and it
    must not be a folder. Checked before any work is done."""
    if path is None:
        return
    try:
        rio.check_output_path(path)
    except OSError as exc:
        _fail(f"{flag}: {exc}")


def _positive(value: float | None, flag: str) -> None:
    if value is not None and not (math.isfinite(value) and value > 0):
        _fail(f"{flag} {value}: must be a finite number > 0")


def _check_brute_size(net: Network, func: Any, limit_name: str) -> None:
    """``--method brute``: refuse a network above the library's size limit (the default
    of ``func``'s ``limit_name``) with the flag's name, before any work is done."""
    from ..subsets import count_for_text, total_subsets

    limit = inspect.signature(func).parameters[limit_name].default
    if net.N > limit:
        _fail(f"--method brute: {count_for_text(total_subsets(net.N))} sub-networks for "
              f"N = {net.N} (refused above N = {limit}); use --method exact or --method auto")


def _fmt_num(x: float | None, spec: str = ".6g") -> str:
    return "n/a" if x is None or not math.isfinite(x) else format(x, spec)


#: The designs the time-domain commands (simulate, isolate) accept.
RUN_DESIGNS = ("retrofit", "conventional", "naive", "zero", "eq2")


def _designs_and_gains(net: Any, design: list[str] | None, gains: Any,
                       default: str) -> tuple[list[str], Any]:
    """``--design`` (repeatable, comma-separated; ``default`` when absent) checked
    against :data:`RUN_DESIGNS`, and the gains file read against ``net`` (needed
    unless every design is ``zero``); exit 2 with one line otherwise."""
    from .. import io as rio

    designs = [d.strip() for item in (design or [default]) for d in item.split(",")
               if d.strip()]
    for d in designs:
        if d not in RUN_DESIGNS:
            _fail(f"--design {d!r}: use retrofit, conventional, naive or zero")
    H = None
    if gains is not None:
        with _errors():
            H = rio.read_gains(gains, net)
    elif any(d != "zero" for d in designs):
        _fail("GAINS.json is needed unless --design zero")
    return designs, H




def _parse_noise(text: str | None) -> dict[str, float]:
    """``--noise 'y=SIGMA,x=SIGMA'`` as ``{"y": sigma, "x": sigma}`` (bad input: one
    line naming the item)."""
    if not text:
        return {}
    out: dict[str, float] = {}
    for item in text.split(","):
        key, sep, val = item.strip().partition("=")
        if not sep or key not in ("y", "x"):
            _fail(f"--noise item {item!r}: expected y=SIGMA and/or x=SIGMA")
        try:
            out[key] = float(val)
        except ValueError:
            _fail(f"--noise item {item!r}: {val!r} is not a number")
        if not (math.isfinite(out[key]) and out[key] >= 0):
            _fail(f"--noise item {item!r}: sigma must be a finite number >= 0")
        if (problem := input_magnitude_problem(out[key])) is not None:
            _fail(f"--noise item {item!r}: sigma {problem}")
    return out


#: ``--noise-cov``: noise intensities (``retro-lmi/noise@1``) instead of ``--noise``.
NoiseCovOpt = Annotated[Path | None, typer.Option(
    "--noise-cov", help="Process and sensor noise intensities W_i, V_i in this JSON file "
    "(retro-lmi/noise@1, as design --noise-cov), sampled with covariances W_i/dt on x and "
    "V_i/dt on y (a discrete-time system: W_i, V_i are the per-sample covariances); "
    "excludes --noise.", show_default=False)]


def _read_noise(noise: str | None, noise_cov: Path | None, net: Network, dt: float
                ) -> dict[str, Any]:
    """The run's noise from ``--noise`` or ``--noise-cov`` (not both: exit 2, one line);
    the intensities become per-sample covariances for the step ``dt``. On a
    discrete-time network the file holds the per-sample covariances themselves (as for
    ``design --noise-cov``, the discrete Kalman filter): they are used as given."""
    if noise_cov is None:
        return dict(_parse_noise(noise))
    if noise is not None:
        _fail("--noise and --noise-cov exclude each other: give standard deviations or "
              "an intensity file, not both")
    from ..observers.kalman import read_noise_cov
    from ..timedomain.simulate.noise import noise_from_intensities

    with _bad_input():
        # discrete time: per-sample covariances, i.e. the conversion with a unit step
        return noise_from_intensities(net, read_noise_cov(noise_cov),
                                      1.0 if net.is_discrete else dt)
    raise AssertionError("unreachable")


#: ``--x0`` / ``--e0``: the initial plant state and estimation error.
X0Opt = Annotated[str | None, typer.Option(
    "--x0", help="Initial plant state: a JSON file or inline JSON {\"ID\": [..], ...} "
    "(ids left out start at 0; default zeros).", show_default=False)]
E0Opt = Annotated[str | None, typer.Option(
    "--e0", help="Initial estimation error e = x_hat - x, same forms as --x0 (the "
    "observers start at x0 + e0; default zeros).", show_default=False)]
GammaOpt = Annotated[str, typer.Option(
    "--gamma", help="Normalisation gamma_i of each local test: network (the DC gain on "
    "the connected network with the design's observer, as the paper) or local (Sigma_i "
    "with O_i alone).")]
ArmAfterOpt = Annotated[float, typer.Option(
    "--arm-after", help="Detector arming time (s): threshold crossings before it are "
    "neither detections nor false alarms (nor cuts with --auto-disconnect).")]


def _parse_initial(text: str | None, flag: str, net: Network) -> dict[str, list[float]] | None:
    """``--x0`` / ``--e0``: a JSON file or inline JSON ``{"id": [values], ...}``,
    checked against ``net`` (bad input: one line naming the flag and the subsystem)."""
    if text is None:
        return None
    from ..timedomain.simulate import initial_vector

    src = text.strip()
    if not src.startswith("{"):
        path = Path(text)
        if not path.is_file():
            _fail(f"{flag} {text!r}: neither inline JSON {{\"ID\": [..]}} nor an existing "
                  "file")
        try:
            src = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            _fail(f"{flag} {text}: cannot read: {exc}")
    try:
        data = json.loads(src)
    except json.JSONDecodeError as exc:
        _fail(f"{flag}: not valid JSON ({exc.msg} at line {exc.lineno} column {exc.colno})")
    if not isinstance(data, dict):
        _fail(f"{flag}: expected a JSON object {{\"ID\": [values], ...}}, got "
              f"{type(data).__name__}")
    out: dict[str, list[float]] = {}
    for sid, val in data.items():
        vals = val if isinstance(val, list) else [val]
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in vals):
            _fail(f"{flag} {sid!r}: expected a list of numbers, got {json.dumps(val)}")
        out[sid] = [float(v) for v in vals]
        big = [v for v in out[sid] if math.isfinite(v) and input_magnitude_problem(v)]
        if big:
            _fail(f"{flag} {sid!r}: {big[0]:g} {input_magnitude_problem(big[0])}")
    try:
        initial_vector(net, out, flag)
    except InvalidOptionError as exc:
        _fail(_first_line(exc))
    return out






AfterCutOpt = Annotated[str, typer.Option(
    "--after-cut", help="The detection unit after a cut: separate (the disconnected "
    "subsystem's observer keeps monitoring its island; the others run on the remaining "
    "network) or unchanged (every observer keeps the full network's couplings).")]


