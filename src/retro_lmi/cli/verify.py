"""The ``retro-lmi verify`` command: gains on every sub-network
(:func:`retro_lmi.verification.verify_gains`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from .. import io as rio
from .common import (
    EXIT_OF_VERDICT,
    JsonOpt,
    _check_brute_size,
    _check_output,
    _check_parallel,
    _errors,
    _fail,
    _flag_words,
    _fmt_num,
    _fmt_subset,
    _load_system,
    _one_of,
    _print_json,
)


@_errors()
def verify(
    system: Annotated[Path, typer.Argument(help="System file (retro-lmi/system@1).")],
    gains: Annotated[Path, typer.Argument(help="Gains file (retro-lmi/gains@1).")],
    method: Annotated[str, typer.Option(help="auto | exact | brute")] = "auto",
    jobs: Annotated[int, typer.Option(help="Workers.")] = 1,
    backend: Annotated[str, typer.Option(help="auto | serial | processes | dask")] = "auto",
    scheduler: Annotated[str | None, typer.Option(help="Existing Dask scheduler "
                                                  "tcp://HOST:PORT.")] = None,
    budget: Annotated[float, typer.Option(help="Seconds (> 0); past it the verification "
                                          "stops, incomplete (exit 3).")] = 60.0,
    margin: Annotated[float, typer.Option(help="Stable means spectral abscissa "
                                          "< -margin (>= 0); on a discrete-time system "
                                          "spectral radius < 1 - margin.")] = 0.0,
    certificate: Annotated[Path | None, typer.Option(
        help="Write the proof of the retrofit verification to this file "
             "(retro-lmi/certificate@1; re-check it with retro-lmi audit SYSTEM FILE).")
    ] = None,
    json_out: JsonOpt = False,
) -> None:
    """Verify the same gains as zero, eq. 2 (conventional) and eq. 6 (retrofit) on
    every sub-network.

    Exit status 0 when the retrofit observer is verified (every sub-network well-posed,
    the retrofit error stable on all of them), 1 when a sub-network is ill-posed or the
    retrofit error is unstable somewhere, 3 when undecided.
    """
    from ..verification import VERIFY_METHODS, verify_gains

    route = _one_of("--method", method, VERIFY_METHODS)
    _check_parallel(jobs, backend, scheduler)
    if not (budget > 0 and math.isfinite(budget)):
        _fail(f"--budget {budget}: must be a finite number of seconds > 0")
    if not (math.isfinite(margin) and margin >= 0):
        _fail(f"--margin {margin}: must be a finite number >= 0")
    _check_output(certificate, "--certificate")
    net = _load_system(system, None)
    if route == "brute":
        _check_brute_size(net, verify_gains, "max_brute")
    H = rio.read_gains(gains, net)
    rep = verify_gains(net, H, method=route, jobs=jobs, margin=margin,
                       backend=backend, scheduler=scheduler, budget=budget)
    verdict = rep.verdict
    cert_line = ""
    if certificate is not None:
        from ..evidence import build_verification_certificate
        from ..io import write_json_atomic

        cert = build_verification_certificate(net, H, margin=margin, budget=budget)
        write_json_atomic(certificate, cert)
        cert_line = (f"  certificate: {certificate} ({cert['verdict']}; re-check: retro-lmi "
                     "audit SYSTEM CERTIFICATE)")
    ill = rep.ill_posed_subsets
    if json_out:
        _print_json(rep.to_dict())
    else:
        typer.echo(f"verification of {gains} on {net.name or 'system'} (N = {net.N}), "
                   f"method {rep.method}, {rep.seconds:.3g} s: {verdict.upper()}")
        if rep.n_ill_posed:
            if ill:
                shown = ", ".join(_fmt_subset(s) for s in ill[:5])
                more = rep.n_ill_posed - min(5, len(ill))
                shown += f" (+{more} more)" if more else ""
            else:
                shown = f"{rep.n_ill_posed:,} (not listed)"
            typer.echo(f"  ill-posed sub-networks: {shown}: I - Z M is singular there, "
                       "so no observer is defined on them (Assumption 1 fails)")
        for name, r in rep.results.items():
            typer.echo(f"  {name:12s} {r.status}: worst "
                       f"{'rho - 1' if net.is_discrete else 'abscissa'} "
                       f"{_fmt_num(r.worst_abscissa, '+.6g')} at {_fmt_subset(r.worst_subset)}; "
                       f"unstable {r.n_unstable:,} of {r.subsets_checked:,}; full network "
                       f"{_fmt_num(r.full_abscissa, '+.6g')}")
        rr = rep["retrofit"]
        typer.echo(f"  retrofit theorem max error {_fmt_num(rr.theorem_max_error, '.2e')}, "
                   f"retrofit condition max {_fmt_num(rr.retrofit_condition_max, '.2e')}")
        for note in rep.notes:  # the library's parameter names as flags
            typer.echo(f"  note: {_flag_words(note)}")
        if cert_line:
            typer.echo(cert_line)
    raise typer.Exit(EXIT_OF_VERDICT[verdict])

