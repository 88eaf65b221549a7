"""The ``retro-lmi check`` command: Assumption 1
(:func:`retro_lmi.resilience.check_assumption1`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated, cast

import typer

from ..numerics import DEFAULT_MARGIN, UNDECIDED_TEXT
from ..subsets import count_for_text
from .common import (
    EXIT_OF_VERDICT,
    ExampleOpt,
    JsonOpt,
    QuietOpt,
    SystemArg,
    _check_brute_size,
    _check_output,
    _check_parallel,
    _errors,
    _fail,
    _flag_words,
    _fmt_num,
    _fmt_subset,
    _hard_budget,
    _load_system,
    _positive,
    _print_json,
    _progress,
)


@_errors()
def check(
    system: SystemArg = None,
    example: ExampleOpt = None,
    method: Annotated[str, typer.Option(help="auto | exact | brute | certificate | "
                                           "search")] = "auto",
    jobs: Annotated[int, typer.Option(help="Worker processes (>= 1).")] = 1,
    margin: Annotated[float, typer.Option(help="Stable means spectral abscissa "
                                          "< -margin (>= 0).")] = DEFAULT_MARGIN,
    budget: Annotated[float, typer.Option(help="Time budget in seconds (> 0): an "
                                          "enumeration predicted or found to take longer "
                                          "stops with the answer undecided (exit 3).")
                      ] = 60.0,
    max_subsets: Annotated[int | None, typer.Option("--max-subsets", help="Enumerate at "
                                                    "most this many sub-networks (>= 1); "
                                                    "more needed: undecided.")] = None,
    backend: Annotated[str, typer.Option(help="auto | serial | processes | dask "
                                         "(dask: a LocalCluster of --jobs workers).")
                       ] = "auto",
    scheduler: Annotated[str | None, typer.Option(help="Existing Dask scheduler, "
                                                  "tcp://HOST:PORT.")] = None,
    checkpoint: Annotated[Path | None, typer.Option(help="Progress file: resume an "
                                                    "interrupted run from it.")] = None,
    max_memory: Annotated[str | None, typer.Option(
        "--max-memory", help="Memory a route may take, e.g. 4GiB or 500MB: an SDP or "
                             "dense matrix predicted to need more is skipped (with a "
                             "note). Default: half of this machine's memory.")] = None,
    first_failure: Annotated[bool, typer.Option("--first-failure", help="Stop at the "
                                                "first counterexample.")] = False,
    no_exact_step: Annotated[bool, typer.Option(
        "--no-exact-step", help="Do not decide in exact rational arithmetic what the "
                                "float enclosures leave open (those sub-networks stay "
                                "undecided).")] = False,
    certificate: Annotated[Path | None, typer.Option(
        help="Write the proof of the verdict to this file (retro-lmi/certificate@1 JSON; "
             "re-check it with retro-lmi audit SYSTEM FILE).")] = None,
    json_out: JsonOpt = False,
    quiet: QuietOpt = False,
) -> None:
    """Check Assumption 1: every sub-network is well-posed and stable.

    Exit status 0 holds, 1 fails, 2 bad input, 3 undecided (with the reason and what
    to try). ``--method search``: the certificate-guided search for large networks.
    """
    from ..resilience import METHODS, Method, check_assumption1

    if method not in METHODS:
        _fail(f"--method {method!r}: use auto, exact, brute, certificate or search")
    if not (math.isfinite(margin) and margin >= 0):
        _fail(f"--margin {margin}: must be a finite number >= 0")
    _positive(budget, "--budget")
    _hard_budget(budget)  # the watchdog's last resort (retro_lmi.cli.main)
    if max_subsets is not None and max_subsets < 1:
        _fail(f"--max-subsets {max_subsets}: must be >= 1")
    if max_subsets is not None and method != "auto":
        _fail(f"--max-subsets applies to --method auto only (it caps the enumeration auto "
              f"may choose), not to --method {method}; use --budget to bound the time")
    _check_parallel(jobs, backend, scheduler)
    memory_limit = None
    if max_memory is not None:
        from ..memory import parse_memory

        try:
            memory_limit = parse_memory(max_memory)
        except ValueError as exc:
            _fail(f"--max-memory: {exc}")
    if checkpoint is not None and method == "certificate":
        _fail("--checkpoint does not apply with --method certificate (a certificate is "
              "one solve, nothing to resume); drop --checkpoint or use --method exact")
    _check_output(checkpoint, "--checkpoint")
    _check_output(certificate, "--certificate")
    if certificate is not None and checkpoint is not None and \
            Path(certificate).resolve() == Path(checkpoint).resolve():
        _fail("--certificate and --checkpoint name the same file")
    net = _load_system(system, example)
    if method == "brute":
        from ..resilience import check_brute_force

        _check_brute_size(net, check_brute_force, "max_subsystems")
    with _progress(not quiet, "checking sub-networks") as prog:
        report = check_assumption1(net, method=cast(Method, method), jobs=jobs,
                                   margin=margin, progress=prog, backend=backend,
                                   scheduler=scheduler, checkpoint=checkpoint,
                                   first_failure=first_failure, budget=budget,
                                   max_subsets=max_subsets, exact_step=not no_exact_step,
                                   max_memory=memory_limit,
                                   on_total=None if prog is None else prog.set_total)
    verdict = report.verdict
    cert_error = ""
    if certificate is not None:
        from ..evidence import write_certificate
        from ..exceptions import InvalidOptionError

        try:
            write_certificate(certificate, net, report, margin=margin, budget=budget)
            report.certificate = str(certificate)
        except (InvalidOptionError, TimeoutError) as exc:
            cert_error = f"--certificate {certificate}: not written: {exc}"
    if json_out:
        d = report.to_dict()
        d["system"] = net.name
        d["N"] = net.N
        _print_json(d)
    else:
        typer.echo(f"Assumption 1 {verdict.upper()} for {net.name or 'system'} "
                   f"(N = {net.N}" + (f", discrete time, dt = {net.dt:g} s)" if net.is_discrete
                                      else ")"))
        if verdict == UNDECIDED_TEXT:
            typer.echo(f"  reason:            {_flag_words(report.reason or 'not given')}")
            if report.advice:
                typer.echo(f"  try:               {_flag_words(report.advice)}")
            if report.undecided_subset:
                typer.echo(f"  undecided at:      {_fmt_subset(report.undecided_subset)}")
        typer.echo(f"  method:            {report.method} ({report.seconds:.3g} s)"
                   + (f", decided by {report.decided_by_text}" if report.decided_by
                      else ""))
        typer.echo(f"  sub-networks:      {count_for_text(report.subsets_checked)} checked "
                   f"of {count_for_text(report.subsets_total)}")
        kind = "upper bound" if report.worst_is_bound else "at " + _fmt_subset(
            report.worst_subset)
        if net.is_discrete:
            typer.echo(f"  worst rho - 1:     {_fmt_num(report.worst_abscissa)} ({kind}; "
                       "stable: spectral radius < 1 - margin)")
        else:
            typer.echo(f"  worst abscissa:    {_fmt_num(report.worst_abscissa)} ({kind})")
        typer.echo(f"  well-posed:        {'yes' if report.well_posed else 'no'}")
        if report.ill_posed_subsets:
            shown = ", ".join(_fmt_subset(s) for s in report.ill_posed_subsets[:5])
            more = report.n_ill_posed - min(5, len(report.ill_posed_subsets))
            typer.echo(f"  ill-posed:         {shown}" + (f" (+{more} more)" if more else ""))
        if report.smallest_unstable is not None:
            typer.echo(f"  smallest unstable: {_fmt_subset(report.smallest_unstable)} "
                       f"({report.n_unstable:,} unstable sub-networks checked)")
        if report.n_undecided:
            typer.echo(f"  undecided:         {report.n_undecided:,} sub-networks")
        if report.certified_margin is not None:
            rule = ("spectral radius <= 1 - margin" if net.is_discrete else
                    "abscissa <= -margin")
            typer.echo(f"  certified margin:  {_fmt_num(report.certified_margin)} (every "
                       f"sub-network has {rule})")
        if report.components is not None:
            typer.echo(f"  components:        {report.components:,} strongly connected")
        if report.witness is not None:
            w = report.witness
            growth = "rho - 1" if net.is_discrete else "abscissa"
            typer.echo(f"  witness:           {_fmt_subset(w['subsystems'])} ({growth} "
                       f"{_fmt_num(w['abscissa'] if w['abscissa'] is not None else math.nan)}"
                       f"; {'minimal' if w['minimal'] else 'not proved minimal'}"
                       f"{', smallest proved' if w['smallest_proved'] else ''})")
        for part in report.open_parts:
            typer.echo(f"  open part:         {len(part['subsystems'])} subsystems "
                       f"({part['reason']})")
        if report.best_candidate is not None:
            b = report.best_candidate
            typer.echo(f"  best candidate:    {_fmt_subset(b['subsystems'])} (abscissa "
                       f"{_fmt_num(b['abscissa'] if b['abscissa'] is not None else math.nan)})")
        if report.certificate is not None:
            typer.echo(f"  certificate:       {report.certificate} (re-check: retro-lmi "
                       "audit SYSTEM CERTIFICATE)")
        for note in report.notes:  # the library's parameter names as flags
            typer.echo(f"  note: {_flag_words(note)}")
    if cert_error:
        typer.echo(cert_error, err=True)
        raise typer.Exit(2)
    raise typer.Exit(EXIT_OF_VERDICT[verdict])

