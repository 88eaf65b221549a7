"""Building a report: :func:`build_report` computes every section of a network's
report into a :class:`~retro_lmi.reporting.results.Report` (figures as PNG bytes).
"""

from __future__ import annotations

import os
import platform
import time
from collections.abc import Mapping
from datetime import UTC, datetime
from importlib import metadata
from typing import Any

from numpy.typing import ArrayLike

from ..io import check_gains
from ..system import Network
from .assumption1 import assumption1_section
from .designs import designs_section
from .gains import gains_section
from .inputs import inputs_section
from .options import VERSION_PACKAGES, ReportOptions
from .residuals import residuals_section
from .results import Report
from .roc import roc_section
from .spectra import spectra_section
from .status import section_statuses

__all__ = ["build_report"]


def _network_section(network: Network) -> dict[str, Any]:
    d = network.dims
    return {
        "name": network.name or "unnamed system",
        "N": network.N,
        "states": d["n"],
        "dims": dict(d),
        "edges": int(network.graph.number_of_edges()),
        "symmetric": bool(network.is_symmetric),
        "algebraic_loops": bool(network.has_algebraic_loops),
        "time_base": ("continuous" if network.dt is None else
                      f"discrete, sampling period {network.dt:g} s (stable: spectral "
                      "radius < 1 - margin)"),
        "dt": network.dt,
        # the words of the growth measure in the tables (spectral radius in discrete time)
        "growth": "rho - 1" if network.is_discrete else "abscissa",
        "growth_long": "rho - 1" if network.is_discrete else "spectral abscissa",
        "stable_rule": ("spectral radius < 1 - margin" if network.is_discrete else
                        "abscissa < -margin"),
        "bound_rule": ("spectral radius <= 1 - it" if network.is_discrete else
                       "abscissa <= -it"),
        "ids": list(network.ids[:30]),
        "ids_more": max(0, network.N - 30),
        "has_references": any(s.m > 0 for s in network.subsystems),
    }


def _network_figure(network: Network) -> bytes:
    from ..plotting import figure_png, plot_coupling_graph

    return figure_png(plot_coupling_graph(network))


#: A distribution :func:`importlib.metadata.version` does not find.
NOT_INSTALLED = "not installed"


def _versions(retro_lmi: str) -> dict[str, str]:
    """``retro_lmi``, ``python`` and every :data:`VERSION_PACKAGES` distribution's
    version (``not installed`` when it is absent)."""
    out = {"retro_lmi": retro_lmi, "python": platform.python_version()}
    for name in VERSION_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = NOT_INSTALLED
    return out


def _provenance(command: str | None) -> dict[str, Any]:
    try:
        version = metadata.version("retro_lmi")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a checkout
        from ..version import __version__ as version
    return {
        "command": command or "python API",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "retro_lmi": version,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": _versions(version),
    }


def build_report(
    network: Network,
    gains: Mapping[str, ArrayLike] | None = None,
    *,
    command: str | None = None,
    options: ReportOptions | None = None,
    comparison: Any = None,
    inputs: Mapping[str, str | os.PathLike[str] | None] | None = None,
) -> Report:
    """Compute every section of a report of ``network``.

    Parameters
    ----------
    network : Network
    gains : mapping, optional
        ``{id: H_i}`` (sign convention ``H_i (y_hat_i - y_i)``). When given they are
        the conventional (eq. 2) and the retrofit (eq. 6) gains; otherwise the
        structured conventional LMI and local Riccati gains (``Q = R = 1``) are used.
    command : str, optional
        The command line shown in the provenance section (default ``"python API"``).
    options : ReportOptions, optional
        Time budgets and the certificate file (default :class:`ReportOptions()`).
    comparison : Comparison, optional
        A :func:`~retro_lmi.timedomain.compare.compare_designs` result; when it holds ROC curves
        (``far`` and ``roc=True``) the report gets an ROC section
        (:func:`~retro_lmi.reporting.roc.roc_section`).
    inputs : mapping, optional
        ``{role: path}`` of the files ``network`` and ``gains`` were read from
        (``"system"``, ``"gains"``, ...): the inputs section lists each with the
        SHA-256 of its bytes; the audit of a certificate reads the ``system`` file.

    Returns
    -------
    Report

    Raises
    ------
    OSError
        An ``inputs`` file cannot be read, or the certificate cannot be written.
    FormatError, DimensionError
        ``gains`` do not fit the network. Expected design failures
        (:data:`DESIGN_FAILURES`) do not raise: they are ``failed`` rows of the
        design table; any other exception is a bug and propagates.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> rep = build_report(load_example("fragile3"))
    >>> rep.assumption1.verdict, rep.design("retrofit").status_text
    ('fails', 'unstable on 1 of 7 sub-networks')
    """
    t0 = time.perf_counter()
    opts = ReportOptions() if options is None else options
    if gains is not None:
        check_gains(network, gains)
    files = {} if inputs is None else {k: v for k, v in inputs.items() if v is not None}
    net_info = _network_section(network)
    inputs_info = inputs_section(network, files, gains_given=gains is not None)
    gains_file = next((f for f in inputs_info["files"] if f["role"] == "gains"), None)
    figures: dict[str, bytes] = {"network": _network_figure(network)}
    a1, certificate = assumption1_section(network, opts, system_path=files.get("system"))
    source = ("" if gains_file is None else
              f"read from the gains file {gains_file['name']} (SHA-256 {gains_file['sha256']})")
    rows, ver = designs_section(network, gains, opts, assumption1=str(a1.verdict),
                                gains_source=source)
    gains_info = gains_section(network, rows, gains_file=gains_file)
    spectra, fig_s = spectra_section(network, rows, opts.figure_budget_s)
    if fig_s is not None:
        figures["spectra"] = fig_s
    residuals, fig_r = residuals_section(network, rows, opts.figure_budget_s)
    if fig_r is not None:
        figures["residuals"] = fig_r
    roc, fig_roc = roc_section(comparison)
    if fig_roc is not None:
        figures["roc"] = fig_roc
    statuses = section_statuses(inputs=inputs_info, assumption1=a1, certificate=certificate,
                                rows=rows, gains=gains_info, spectra=spectra,
                                residuals=residuals, figures=figures, network=net_info,
                                roc=roc)
    return Report(
        title=f"retro_lmi report: {net_info['name']}",
        network=net_info, assumption1=a1, designs=rows, verification=ver,
        spectra=spectra, residuals=residuals, provenance=_provenance(command),
        options=opts, figures=figures, seconds=time.perf_counter() - t0, roc=roc,
        inputs=inputs_info, gains=gains_info, certificate=certificate, statuses=statuses)
