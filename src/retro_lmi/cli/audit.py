"""The ``retro-lmi audit`` command: re-check a certificate independently of the checker
(:func:`retro_lmi.auditor.audit`)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Annotated

import typer

from .common import JsonOpt, _errors, _fail, _print_json


@_errors()
def audit(
    system: Annotated[Path, typer.Argument(help="System file (retro-lmi/system@1).")],
    certificate: Annotated[Path, typer.Argument(help="Certificate file "
                                                "(retro-lmi/certificate@1).")],
    budget: Annotated[float, typer.Option(help="Seconds (> 0); past it the audit stops, "
                                          "undecided (exit 3).")] = 60.0,
    json_out: JsonOpt = False,
) -> None:
    """Re-check a certificate of `retro-lmi check` in exact arithmetic, with a program that
    shares no code with the checker.

    Exit status 0 when the certificate proves its verdict for this system, 1 when it
    does not (another system, a failing inequality, an incomplete enumeration, a witness
    that is not unstable), 2 bad input, 3 when the audit cannot tell within its budget.
    """
    from ..auditor import AuditInputError
    from ..auditor import audit as run_audit

    if not (budget > 0 and math.isfinite(budget)):
        _fail(f"--budget {budget}: must be a finite number of seconds > 0")
    try:
        res = run_audit(system, certificate, budget=budget)
    except AuditInputError as exc:
        _fail(str(exc).splitlines()[0] if str(exc) else "bad input")
    if json_out:
        _print_json(res.to_dict())
    else:
        typer.echo(f"audit of {certificate} (verdict {res.verdict}) against {system}, "
                   f"{res.seconds:.3g} s: {res.status.upper()}")
        typer.echo(f"  {res.reason}")
        for p in res.parts[:20]:
            members = ", ".join(p["subsystems"][:10]) + (", ..." if len(p["subsystems"]) > 10
                                                        else "")
            typer.echo(f"  part {{{members}}} {p['kind']}: {p['status']}: {p['detail']}")
        if len(res.parts) > 20:
            typer.echo(f"  ... {len(res.parts) - 20} more parts (--json lists them all)")
    raise typer.Exit(res.exit_code)
