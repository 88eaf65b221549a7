"""The public functions for the three users: ``import retro_lmi as rl``.

Each is a plain function over a :class:`~retro_lmi.system.Network` returning a result
object; the modules behind them are imported when a function is called, so that
``import retro_lmi`` loads neither a solver nor pandapower.

* :func:`check` - Assumption 1 (every sub-network stable and well-posed);
* :func:`design` - observer gains (``zero``, ``conventional``, ``naive``, ``retrofit``);
* :func:`verify` - the gains' error dynamics on every sub-network, with the CLI's
  verdict (``.passed``);
* :func:`report` - a design-verification report (optionally written to a file);
* :func:`cigre_lv_five`, :func:`grid_from_pandapower` - the paper's inverter networks.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import TYPE_CHECKING, Any

from numpy.typing import ArrayLike

if TYPE_CHECKING:  # pragma: no cover - imports for the annotations only
    from .grids import FeederModel
    from .observers.designs import Design, DesignMethod
    from .report import Format, Report, ReportOptions
    from .resilience import Assumption1Report, Method
    from .system import Network
    from .verify import VerificationReport

__all__ = ["check", "cigre_lv_five", "design", "grid_from_pandapower", "report", "verify"]


def check(network: Network, method: Method = "auto", *,
          certificate: str | os.PathLike[str] | None = None,
          **options: Any) -> Assumption1Report:
    """Decide Assumption 1: every sub-network stable and well-posed.

    Parameters
    ----------
    network : Network
    method : {"auto", "exact", "brute", "certificate", "search"}
    certificate : path, optional
        Write the proof of the verdict there (``retro-lmi/certificate@1`` JSON, see
        :mod:`retro_lmi.evidence`); re-check it with :func:`retro_lmi.auditor.audit`.
    **options
        Passed to :func:`retro_lmi.resilience.check_assumption1` (``margin``,
        ``budget``, ``jobs``, ``checkpoint``, ...).

    Returns
    -------
    Assumption1Report
        ``.holds``, ``.verdict`` (holds | fails | undecided), ``.worst_abscissa``,
        ``.worst_subset``, ``.smallest_unstable``, ``.certificate``, ``.to_dict()``.

    Examples
    --------
    >>> import retro_lmi as rl
    >>> rl.check(rl.load_example("path6")).verdict
    'holds'
    """
    from .numerics import DEFAULT_MARGIN
    from .resilience import check_assumption1

    report = check_assumption1(network, method=method, **options)
    if certificate is not None:
        from .evidence import write_certificate

        write_certificate(certificate, network, report,
                          margin=float(options.get("margin", DEFAULT_MARGIN)),
                          budget=options.get("budget", 60.0))
        report.certificate = str(certificate)
    return report


def design(network: Network, method: DesignMethod = "retrofit", *,
           noise_cov: Mapping[str, Any] | None = None, **options: Any) -> Design:
    """Design observer gains.

    Parameters
    ----------
    network : Network
    method : {"retrofit", "conventional", "naive", "zero"}
    noise_cov : mapping, optional
        ``retrofit``: per subsystem id ``{"process": W_i, "sensor": V_i}`` (and/or a
        shared ``"default"``); the local gains are then the Kalman-Bucy gains of these
        covariances (:func:`retro_lmi.observers.kalman.kalman_gain`).
    **options
        The design's options (``decay``, ``region``, ``lqr_q``, ``lqr_r``, ...; see
        :mod:`retro_lmi.observers.designs`). Unknown options raise.

    Returns
    -------
    Design
        ``.gains`` (``{id: H_i}``), ``.status``, ``.notes`` and the settings.

    Examples
    --------
    >>> import retro_lmi as rl
    >>> sorted(rl.design(rl.load_example("path6"), "zero").gains)[:2]
    ['s1', 's2']
    """
    from .observers.designs import design as _design

    if noise_cov is not None:
        options["noise_cov"] = noise_cov
    return _design(network, method, **options)


def _gains_of(design_or_gains: Any) -> Mapping[str, ArrayLike]:
    gains = getattr(design_or_gains, "gains", design_or_gains)
    if not isinstance(gains, Mapping):
        from .exceptions import BadInputError

        raise BadInputError("give a Design or a mapping {id: H_i} of gains")
    return gains


def verify(network: Network, design_or_gains: Any, **options: Any) -> VerificationReport:
    """Verify gains on every sub-network, for the conventional (eq. 2), the retrofit
    (eq. 6) and the ``H_i = 0`` error dynamics.

    Parameters
    ----------
    network : Network
    design_or_gains : Design or mapping
        A :class:`~retro_lmi.observers.designs.Design` or ``{id: H_i}``.
    **options
        Passed to :func:`retro_lmi.verify.verify_gains` (``method``, ``margin``,
        ``budget``, ``jobs``, ...).

    Returns
    -------
    VerificationReport
        ``.passed`` (the CLI's verdict: every design stable where it promised),
        ``.verdict`` (verified | fails | undecided), per design the worst abscissa.
    """
    from .verify import verify_gains

    return verify_gains(network, _gains_of(design_or_gains), **options)


def report(network: Network, gains: Any = None, options: ReportOptions | None = None, *,
           path: str | os.PathLike[str] | None = None, format: Format | None = None,
           command: str | None = None,
           inputs: Mapping[str, str | os.PathLike[str] | None] | None = None) -> Report:
    """Build a design-verification report (and write it when ``path`` is given).

    Parameters
    ----------
    network : Network
    gains : Design or mapping, optional
        The gains to report (default: the structured conventional LMI and local
        Riccati gains).
    options : ReportOptions, optional
        Time budgets.
    path : path, optional
        Write the report there (``.html``, ``.md`` or ``.json``, atomically).
    format : str, optional
        Override the format given by the suffix.
    command : str, optional
        The command line to print in the report.
    inputs : mapping, optional
        ``{role: path}`` of the files the network and gains were read from
        (``"system"``, ``"gains"``): the report lists each with the SHA-256 of its bytes.

    Returns
    -------
    Report
    """
    from .report import build_report, write_report

    rep = build_report(network, None if gains is None else _gains_of(gains), command=command,
                       options=options, inputs=inputs)
    if path is not None:
        write_report(rep, path, format)
    return rep


def cigre_lv_five(**options: Any) -> FeederModel:
    """The paper's CIGRE LV five-customer feeder (see
    :func:`retro_lmi.grids.cigre_lv_five`); ``.network`` is the model."""
    from .grids import cigre_lv_five as _cigre

    return _cigre(**options)


def grid_from_pandapower(net: Any, dg_buses: Any = None, **options: Any) -> FeederModel:
    """The paper's inverter network on a pandapower net as saved (see
    :func:`retro_lmi.grids.feeder_from_pandapower`); ``.network`` is the model."""
    from .grids import feeder_from_pandapower

    return feeder_from_pandapower(net, dg_buses, **options)
