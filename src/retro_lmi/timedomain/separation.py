"""Detection after disconnection: the separated detection subunit against a detection
unit that is not reconfigured.

When ``Sigma_j`` is cut (at its alarm, or at a given time) while its attack continues,
:func:`separation_report` runs each design under both reconfigurations of
:class:`~retro_lmi.timedomain.simulate.Simulator` (``after_cut="separate"``: the subunit ``O_j``
is separated with ``Sigma_j`` and keeps monitoring the island, the others run on the
remaining network; ``"unchanged"``: every observer keeps the full network's couplings)
and reports, per design and mode:

(a) **the separated subunit's error dynamics on the island**: the spectral abscissa of
    the realised island observer's error matrix (eq. 2: ``A_j + H_j C_j``; retrofit:
    the eq. 6 error system on ``{j}``, whose spectrum is
    ``spec A_j U spec(A_j + H_j C_j)``) next to that closed form;
(b) **the remaining observers**: the abscissa of their error matrix on the remaining
    network (separate), or of the full network's observer that keeps running
    (unchanged; stable, but its model no longer matches the cut plant);
(c) **the attacked subsystem's test after the cut**: the fraction of the samples after
    the cut at which its normalised statistic ``||eps_j|| / (|a| ||gamma_j||)`` is
    above the threshold, its final value, and the steady state predicted
    independently (separate: the island alone, its DC gain from the attack to
    ``eps_j``; unchanged: the DC gain of the joint system on the cut topology);
(d) **the healthy subsystems after the cut**: the peak of each one's normalised
    statistic after the cut and the ones above the threshold (false alarms), and, when
    cutting at alarms, the healthy subsystems cut.

**Discrete time** (a network with a sampling period): the same analysis on the
difference equations. Every "abscissa" is then ``rho - 1`` (stable: ``< 0``), the DC
gains are taken at ``z = 1`` (``C (I - F)^{-1} G + D``: the steady state of a held step
attack), and the cut happens at a sample.

The runs and the normalisation ``gamma_i`` are those of
:func:`retro_lmi.timedomain.compare.compare_designs` (with ``auto_disconnect`` when cutting at
alarms), so the numbers agree with ``retro-lmi simulate --after-cut ...``.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..exceptions import BadInputError, InvalidOptionError, UndecidedError
from ..io import NetworkLike, as_network
from ..kernels import spectral_abscissa
from ..numerics import STABLE, UNSTABLE
from ..observers.realize import error_matrix
from ..options import as_list, one_of
from ..results import ResultMixin, finite_or_none
from ..system import Network
from .attacks import Attack
from .compare import compare_designs, gains_for
from .comparison import ComparisonRow
from .detect import NormalizedThreshold, residual_dc_gain, residual_slices
from .detect.gain import joint_stability
from .settings import RunSettings, attack_scenarios
from .simulate import (
    AFTER_CUT,
    DESIGN_NAMES,
    OBSERVER_KIND,
    AfterCut,
    DesignName,
    Simulator,
    disconnect,
)

__all__ = ["SeparationCase", "SeparationReport", "island_modes", "separation_report"]

FloatArray = NDArray[np.float64]


def _abscissa(F: FloatArray, discrete: bool = False) -> tuple[float, bool | None]:
    """The spectral abscissa of ``F`` (the largest over its strongly connected blocks,
    numerically) and the verdict of its enclosure (True stable, False unstable, None
    undecided in floating point)."""
    if not F.size:
        return -math.inf, True
    code, value, _, _ = joint_stability(F, discrete=discrete)
    return value, None if code not in (STABLE, UNSTABLE) else code == STABLE


@dataclass
class SeparationCase:
    """One design under one reconfiguration (``after_cut``).

    Attributes
    ----------
    design, after_cut, attacked : str
    attack : str
        The attack's label.
    cut_time : float or None
        When ``Sigma_j`` was cut (None: never, its test did not alarm).
    remaining : tuple of str
        The subsystems still connected just after the cut.
    subunit_abscissa : float or None
        (a) Abscissa of the separated subunit's error matrix on the island, from the
        realisation (None under ``unchanged``: ``O_j`` is not separated).
    subunit_abscissa_closed_form : float
        (a) ``max Re spec(A_j + H_j C_j)`` (eq. 2) or also over ``spec A_j``
        (retrofit).
    remaining_abscissa : float or None
        (b) Separate: abscissa of the remaining observers' error matrix on the
        remaining network; unchanged: of the full network's observer matrix
        (numerical eigenvalues of its strongly connected blocks).
    remaining_stable : bool or None
        (b) Its verdict from a floating-point enclosure (None: undecided, or nothing
        remains).
    attacked_fraction_above : float or None
        (c) Fraction of the samples after the cut with the attacked test above the
        threshold.
    attacked_final : float or None
        (c) The attacked test's normalised statistic at the end of the run.
    attacked_predicted : float or None
        (c) Its steady state predicted by a DC gain (see the module docstring).
    island_dc_gain : list of float
        (c) DC gain of the island ``Sigma_j`` with its own observer from the attack to
        ``eps_j`` (per unit of attack), whatever the mode.
    healthy_peak : dict
        (d) ``{id: peak normalised statistic after the cut}`` of the healthy ones.
    healthy_alarms : list of str
        (d) Healthy subsystems above the threshold after the cut.
    wrong_cuts : list of str
        Healthy subsystems cut at their own alarm (cutting at alarms).
    threshold : float
    """

    design: str
    after_cut: str
    attacked: str
    attack: str
    cut_time: float | None
    remaining: tuple[str, ...]
    subunit_abscissa: float | None
    subunit_abscissa_closed_form: float
    remaining_abscissa: float | None
    remaining_stable: bool | None
    attacked_fraction_above: float | None
    attacked_final: float | None
    attacked_predicted: float | None
    island_dc_gain: list[float]
    healthy_peak: dict[str, float] = field(default_factory=dict)
    healthy_alarms: list[str] = field(default_factory=list)
    wrong_cuts: list[str] = field(default_factory=list)
    threshold: float = 0.95

    @property
    def still_detects(self) -> bool | None:
        """(c) The attacked test stays above the threshold at every sample after the
        cut (None: no cut)."""
        if self.attacked_fraction_above is None:
            return None
        return self.attacked_fraction_above == 1.0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready (``inf`` and ``nan`` as None)."""
        d = asdict(self)
        for k, v in d.items():
            if isinstance(v, float):
                d[k] = finite_or_none(v)
        d["remaining"] = list(self.remaining)
        d["healthy_peak"] = {k: finite_or_none(v) for k, v in self.healthy_peak.items()}
        d["still_detects"] = self.still_detects
        return d


@dataclass(repr=False)
class SeparationReport(ResultMixin):
    """What :func:`separation_report` found: a :class:`SeparationCase` per (design,
    ``after_cut``)."""

    system: str
    attacked: str
    cases: list[SeparationCase]
    settings: dict[str, Any] = field(default_factory=dict)

    def case(self, design: str, after_cut: str = "separate") -> SeparationCase:
        """The case of ``design`` under ``after_cut``."""
        for c in self.cases:
            if c.design == design and c.after_cut == after_cut:
                return c
        raise KeyError(f"no case for design {design!r} with after_cut {after_cut!r}")

    def to_dict(self) -> dict[str, Any]:
        """``system``, ``attacked``, ``settings`` and ``cases`` (each
        :meth:`SeparationCase.to_dict`)."""
        return {"system": self.system, "attacked": self.attacked,
                "settings": dict(self.settings),
                "cases": [c.to_dict() for c in self.cases]}

    def _rows(self) -> list[dict[str, Any]]:
        return [c.to_dict() for c in self.cases]

    def _summary(self) -> list[tuple[str, Any]]:
        return [("system", self.system), ("attacked", self.attacked),
                ("cases", len(self.cases))]


def island_modes(network: Network, gains: Mapping[str, Any], subsystem: str,
                 design: DesignName) -> tuple[FloatArray, float]:
    """The separated subunit's error matrix on the island ``{subsystem}`` (from the
    realisation) and the closed-form abscissa of its modes.

    Parameters
    ----------
    network : Network
    gains : mapping
        ``{id: H_i}`` (ignored for ``zero``).
    subsystem : str
    design : str
        A design name of :data:`retro_lmi.timedomain.simulate.DESIGN_NAMES`.

    Returns
    -------
    (ndarray, float)
        The error matrix, and ``max Re spec(A_j + H_j C_j)`` (eq. 2) or
        ``max(Re spec A_j, Re spec(A_j + H_j C_j))`` (retrofit); on a discrete-time
        network the same with the spectral radius minus 1.

    Examples
    --------
    >>> from retro_lmi.system import Network, Subsystem
    >>> net = Network([Subsystem("a", [[-1.0]], [[0.0]], [[0.0]], [[1.0]])])
    >>> E, closed = island_modes(net, {"a": [[-2.0]]}, "a", "retrofit")
    >>> sorted(np.linalg.eigvals(E).real.round(6).tolist()), closed
    ([-3.0, -1.0], -1.0)
    """
    s = network[subsystem]
    H = (np.zeros((s.n, s.l)) if design == "zero"
         else np.asarray(gains[subsystem], dtype=float))
    kind = OBSERVER_KIND[design]
    island = Network([s], {}, name=f"island {subsystem}", dt=network.dt)
    E = error_matrix(island, {subsystem: H}, kind=kind)
    A = np.asarray(s.A, dtype=float)
    closed = _growth(A + H @ np.asarray(s.C, dtype=float), network.is_discrete)
    if kind == "retrofit":
        closed = max(closed, _growth(A, network.is_discrete))
    return E, float(closed)


def _growth(M: FloatArray, discrete: bool) -> float:
    """The spectral abscissa of ``M`` (discrete time: ``rho(M) - 1``), numerically."""
    if not discrete:
        return spectral_abscissa(M)
    return float(np.max(np.abs(np.linalg.eigvals(M)), initial=0.0)) - 1.0 if M.size \
        else -math.inf


def separation_report(
    network: NetworkLike,
    gains: Any,
    attack: Attack | str,
    designs: str | Sequence[str] = ("zero", "conventional", "retrofit"),
    settings: RunSettings | None = None,
    *,
    cut_at: float | None = None,
    modes: str | Sequence[str] = AFTER_CUT,
    **options: Any,
) -> SeparationReport:
    """Detection after ``Sigma_j`` is cut while its attack continues, with the
    detection unit separated and not reconfigured.

    The module docstring says what is measured, (a) to (d).

    Parameters
    ----------
    network : Network, FeederModel or path
    gains : Design, mapping or None
        As for :func:`~retro_lmi.timedomain.compare.compare_designs`.
    attack : Attack or str
        A step attack (it continues to the end of the run) on ``Sigma_j``.
    designs : str or sequence of str
    settings : RunSettings, optional
        ``t_end``, ``dt``, ``threshold``, ``x0``, ``e0``, ``arm_after``, ``gamma``
        (:class:`~retro_lmi.timedomain.settings.RunSettings`); the cut and the mode are
        this function's (``cut_at``, ``modes``), and the runs are noise-free.
    cut_at : float, optional
        Cut ``Sigma_j`` at this time (s); default: at its alarm (``auto_disconnect``,
        every subsystem cut at its own alarm).
    modes : str or sequence of str
        The reconfigurations compared (default both).
    **options
        Fields of :class:`~retro_lmi.timedomain.settings.RunSettings`.

    Returns
    -------
    SeparationReport

    Raises
    ------
    InvalidOptionError
        An attack that is not a step, ``cut_at`` outside ``[0, t_end)``, an unknown
        mode, and everything ``compare_designs`` refuses.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> rep = separation_report(radial_feeder(2), None, "s1:r[0]:step:1@1", "zero",
    ...                         t_end=6.0)
    >>> c = rep.case("zero")
    >>> c.still_detects, c.remaining_stable, c.healthy_alarms
    (True, True, [])
    """
    network = as_network(network)
    run = RunSettings.build(settings, **options).validate(network, task="separation")
    if not isinstance(attack, str | Attack):
        raise TypeError(f"attack: give one Attack or its string; got {type(attack).__name__}")
    scenarios = attack_scenarios(network, [[attack]], run.t_end)
    run.check_scenarios(scenarios, "separation")
    a = scenarios[0][0]
    if cut_at is not None and not (isinstance(cut_at, int | float) and
                                   0 <= cut_at < run.t_end):
        raise InvalidOptionError(f"cut_at == {cut_at!r}, must be in [0, t_end)")
    cut_modes = [one_of("mode", m, AFTER_CUT) for m in as_list(modes, "modes")]
    names = [one_of("design", d, DESIGN_NAMES,
                    message=f"design {d!r}: use {', '.join(DESIGN_NAMES)}")
             for d in as_list(designs, "designs")]
    events = () if cut_at is None else (disconnect([a.subsystem], float(cut_at)),)
    cases = []
    for mode in cut_modes:
        per_mode = RunSettings.build(run, events=events, auto_disconnect=cut_at is None,
                                     after_cut=mode)
        cmp = compare_designs(network, gains, names, attacks=[[a]], settings=per_mode,
                              keep_results=True)
        for name, row in zip(names, cmp.rows, strict=True):
            cases.append(_case(network, gains, row, name, a, mode, run.test_threshold,
                               run.step))
    record = {"t_end": run.t_end, "dt": run.step, "time_base": network.time_base,
              "sample_period": network.dt, "threshold": run.test_threshold,
              "cut_at": "alarm" if cut_at is None else float(cut_at),
              "attack": a.label, "modes": list(cut_modes), "designs": list(names)}
    return SeparationReport(network.name, a.subsystem, cases, record)


def _case(network: Network, gains: Any, row: ComparisonRow, d: DesignName, a: Attack,
          mode: AfterCut, threshold: float, dt: float) -> SeparationCase:
    """One row of ``compare_designs`` (design ``d``) read after the cut of
    ``a.subsystem``."""
    j = a.subsystem
    g = gains_for(gains, d)
    H = ({s.id: np.zeros((s.n, s.l)) for s in network.subsystems}
         if g is None or d == "zero" else g)
    E, closed = island_modes(network, H, j, d)
    kind = OBSERVER_KIND[d]
    discrete = network.is_discrete
    island = Network([network[j]], {}, name=f"island {j}", dt=network.dt)
    sim_j = Simulator(island, {j: H[j]}, design=d, dt=dt)
    dc_island = residual_dc_gain(sim_j, a)[j]
    gamma_j = float(np.linalg.norm(row.gamma[j]))
    res = row.result
    assert res is not None  # keep_results
    cut_time, remaining = None, tuple(network.ids)
    for t_change, conn in res.topology:
        if j not in conn:
            cut_time, remaining = float(t_change), tuple(conn)
            break
    healthy = [k for k in network.ids if k != j]
    base = SeparationCase(d, mode, j, a.label, cut_time, remaining, None, closed, None,
                          None, None, None, None, [float(v) for v in dc_island],
                          wrong_cuts=[k for k in row.alarms if k != j],
                          threshold=float(threshold))
    if cut_time is None:
        return base
    if mode == "separate":
        base.subunit_abscissa = _abscissa(E, discrete)[0]
        if remaining:
            base.remaining_abscissa, base.remaining_stable = _abscissa(
                error_matrix(network, H, remaining, kind=kind), discrete)
        base.attacked_predicted = float(np.linalg.norm(dc_island)) / gamma_j
    else:
        base.remaining_abscissa, base.remaining_stable = _abscissa(
            error_matrix(network, H, kind=kind), discrete)
        sim = Simulator(network, g, design=d, dt=dt, after_cut="unchanged")
        try:
            dc = residual_dc_gain(sim, a, connected=remaining)[j]
            base.attacked_predicted = float(np.linalg.norm(dc)) / gamma_j
        except (BadInputError, UndecidedError):  # pragma: no cover - unstable cut plant
            base.attacked_predicted = None
    stat = NormalizedThreshold(residual_slices(network), row.gamma, threshold,
                               1.0 / abs(a.amplitude)).statistic(res.residual, dt)
    after = res.t > cut_time + 1e-12
    cols = {k: i for i, k in enumerate(residual_slices(network))}
    s_j = stat[after, cols[j]]
    base.attacked_fraction_above = float(np.mean(s_j > threshold)) if s_j.size else None
    base.attacked_final = float(stat[-1, cols[j]])
    base.healthy_peak = {k: float(np.max(stat[after, cols[k]], initial=0.0))
                         for k in healthy}
    base.healthy_alarms = [k for k in healthy if base.healthy_peak[k] > threshold]
    return base
