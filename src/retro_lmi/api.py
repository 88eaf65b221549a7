"""The public functions for the three users: ``import retro_lmi as rl``.

Each is a plain function over a :class:`~retro_lmi.system.Network` returning a result
object; the modules behind them are imported when a function is called, so that
``import retro_lmi`` loads neither a solver nor pandapower. Each takes what a user
naturally has: for ``network`` a ``Network``, a
:class:`~retro_lmi.grids.FeederModel` (its ``.network``) or the path of a
``retro-lmi/system@1`` file (:func:`retro_lmi.io.as_network`); for gains a
:class:`~retro_lmi.observers.designs.Design` or ``{id: H_i}``
(:func:`retro_lmi.io.as_gains`). Anything else is a ``TypeError`` naming the
parameter.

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

from .io import NetworkLike, as_gains, as_network

if TYPE_CHECKING:  # pragma: no cover - imports for the annotations only
    from .grids import FeederModel
    from .observers.designs import Design, DesignMethod
    from .reporting import Format, Report, ReportOptions
    from .resilience import Assumption1Report, Method
    from .verification import VerificationReport

__all__ = ["check", "cigre_lv_five", "design", "grid_from_pandapower", "report", "verify"]


def check(network: NetworkLike, method: Method = "auto", *,
          certificate: str | os.PathLike[str] | None = None,
          **options: Any) -> Assumption1Report:
    """Decide Assumption 1: every sub-network stable and well-posed.

    Parameters
    ----------
    network : Network, FeederModel or path
        A network, a feeder model (its ``.network``) or a ``retro-lmi/system@1`` file.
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

    network = as_network(network)
    report = check_assumption1(network, method=method, **options)
    if certificate is not None:
        from .evidence import write_certificate

        write_certificate(certificate, network, report,
                          margin=float(options.get("margin", DEFAULT_MARGIN)),
                          budget=options.get("budget", 60.0))
        report.certificate = str(certificate)
    return report


def design(network: NetworkLike, method: DesignMethod = "retrofit", *,
           noise_cov: Mapping[str, Any] | None = None, **options: Any) -> Design:
    """Design observer gains.

    Parameters
    ----------
    network : Network, FeederModel or path
        As for :func:`check`.
    method : {"retrofit", "conventional", "naive", "zero"}
    noise_cov : mapping, optional
        ``retrofit``: per subsystem id ``{"process": W_i, "sensor": V_i}`` (and/or a
        shared ``"default"``); the local gains are then the Kalman gains of this noise:
        Kalman-Bucy gains of intensities on a continuous-time network
        (:func:`retro_lmi.observers.kalman.kalman_gain`), the steady-state discrete
        Kalman filter of per-sample covariances on a discrete-time one
        (:func:`retro_lmi.observers.kalman.discrete_kalman_gain`).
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
    return _design(as_network(network), method, **options)


def verify(network: NetworkLike, design_or_gains: Any, **options: Any) -> VerificationReport:
    """Verify gains on every sub-network, for the conventional (eq. 2), the retrofit
    (eq. 6) and the ``H_i = 0`` error dynamics.

    Parameters
    ----------
    network : Network, FeederModel or path
        As for :func:`check`.
    design_or_gains : Design or mapping
        A :class:`~retro_lmi.observers.designs.Design` or ``{id: H_i}``.
    **options
        Passed to :func:`retro_lmi.verification.verify_gains` (``method``, ``margin``,
        ``budget``, ``jobs``, ...).

    Returns
    -------
    VerificationReport
        ``.passed`` (the CLI's verdict: every design stable where it promised),
        ``.verdict`` (verified | fails | undecided), per design the worst abscissa.
    """
    from .verification import verify_gains

    return verify_gains(as_network(network), as_gains(design_or_gains, "design_or_gains"),
                        **options)


def report(network: NetworkLike, gains: Any = None, options: ReportOptions | None = None, *,
           path: str | os.PathLike[str] | None = None, format: Format | None = None,
           command: str | None = None,
           inputs: Mapping[str, str | os.PathLike[str] | None] | None = None) -> Report:
    """Build a design-verification report (and write it when ``path`` is given).

    Parameters
    ----------
    network : Network, FeederModel or path
        As for :func:`check`.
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
    from .reporting import build_report, write_report

    rep = build_report(as_network(network), None if gains is None else as_gains(gains),
                       command=command, options=options, inputs=inputs)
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
    :func:`retro_lmi.grids.feeder_from_pandapower`); ``.network`` is the model.

    Parameters
    ----------
    net : pandapower net
        The net itself; a saved one is read with ``pandapower.from_json(path)`` (a path
        is refused with a ``TypeError`` saying so).
    dg_buses : sequence of bus names or indices, optional
        Customers with a DG inverter.
    **options
        Passed to :func:`retro_lmi.grids.feeder_from_pandapower`.

    Returns
    -------
    FeederModel
    """
    if isinstance(net, str | os.PathLike):
        raise TypeError(f"net: give a pandapower net, not a path ({os.fspath(net)!r}); read "
                        "a saved one with pandapower.from_json(path)")
    from .grids import feeder_from_pandapower

    return feeder_from_pandapower(net, dg_buses, **options)
