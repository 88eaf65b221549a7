"""The ``retro-lmi discretize`` command: a continuous system sampled at a period
(:func:`retro_lmi.system.discretize`), written as a discrete ``retro-lmi/system@1`` file.

Exit status: 0 written; 2 bad input (a discrete system, a period that is not > 0, an
unknown method, an output that cannot be written); 4 internal error.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer

from .. import io as rio
from .common import JsonOpt, _check_output, _errors, _fail, _load_system, _print_json


@_errors()
def discretize(
    system: Annotated[Path, typer.Argument(help="Continuous-time system file "
                                           "(retro-lmi/system@1).")],
    dt: Annotated[float, typer.Option("--dt", help="Sampling period (s).")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Write the discrete "
                                         "system here (retro-lmi/system@1 with dt).")],
    method: Annotated[str, typer.Option(help="zoh (each subsystem's inputs held "
                                        "between samples) or tustin (bilinear).")] = "zoh",
    json_out: JsonOpt = False,
) -> None:
    """Sample a continuous network: each subsystem discretised on its own, its inputs
    held between samples, the couplings acting at the samples.

    A subsystem whose own dynamics are fast for the period (a pole with |lambda| T > 1)
    is named in a note.
    """
    from ..system import DISCRETIZE_METHODS, SamplingWarning
    from ..system import discretize as sample

    if not (math.isfinite(dt) and dt > 0):
        _fail(f"--dt {dt}: must be a finite sampling period > 0 (s)")
    if method not in DISCRETIZE_METHODS:
        _fail(f"--method {method!r}: use {' or '.join(DISCRETIZE_METHODS)}")
    _check_output(output, "-o")
    net = _load_system(system, None)
    if net.is_discrete:
        _fail(f"{system}: the system is already discrete (dt = {net.dt:g} s); give a "
              "continuous-time system")
    notes: list[str] = []
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", SamplingWarning)
        sampled = sample(net, dt, method)
    notes += [str(w.message) for w in caught if issubclass(w.category, SamplingWarning)]
    rio.write_system(output, sampled)
    report: dict[str, Any] = {"system": net.name, "output": str(output), "dt": sampled.dt,
                              "method": method, "time_base": sampled.time_base,
                              "subsystems": sampled.N, "notes": notes}
    if json_out:
        _print_json(report)
        return
    typer.echo(f"sampled {net.name or 'system'} at {sampled.dt:g} s ({method}): "
               f"{sampled.N} subsystems written to {output}")
    for note in notes:
        typer.echo(f"  note: {note}")
