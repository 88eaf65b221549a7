"""The result of :func:`retro_lmi.timedomain.compare.compare_designs`: :class:`ComparisonRow`
(one design under one attack scenario) and :class:`Comparison` (all of them, with a
readable ``repr``, ``_repr_html_``, ``to_dict``, ``to_frame`` and ``plot``)."""

from __future__ import annotations

import html
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .attacks import Attack
from .detect import DelayAtFalseAlarmRate, LocalDetection, RocCurve
from .figures import plot_comparison, plot_roc
from .simulate import SimulationResult

__all__ = ["Comparison", "ComparisonRow"]

FloatArray = NDArray[np.float64]


def _json_float(x: float) -> float | None:
    """``x``, or None when it is not finite (JSON has no nan)."""
    return float(x) if math.isfinite(x) else None


@dataclass
class ComparisonRow:
    """One design under one attack scenario.

    Attributes
    ----------
    design : str
    attacks : tuple of Attack
        The scenario (empty: no attack); the first is the one measured.
    topology, alarms
        As in :class:`~retro_lmi.timedomain.simulate.SimulationResult`.
    gamma : dict
        ``{id: gamma_i}``: each local test's normalisation (empty without an attack).
    detections : dict
        ``{id: LocalDetection}`` of every local test (empty without an attack).
    peak_deviation_healthy : dict
        ``{id: max_t |y_i - y_i^nominal|}`` of the subsystems not attacked.
    residual_final : dict
        ``{id: residual at t_end}``.
    delay_at_far : dict
        ``{test: DelayAtFalseAlarmRate}`` (with ``far``).
    roc : dict
        ``{test: RocCurve}`` (with ``far`` and ``roc``), on the same runs.
    result : SimulationResult or None
        The run's trajectories (``keep_results=True``).
    """

    design: str
    attacks: tuple[Attack, ...]
    topology: list[tuple[float, tuple[str, ...]]]
    alarms: dict[str, float]
    gamma: dict[str, FloatArray] = field(default_factory=dict)
    detections: dict[str, LocalDetection] = field(default_factory=dict)
    peak_deviation_healthy: dict[str, float] = field(default_factory=dict)
    residual_final: dict[str, list[float]] = field(default_factory=dict)
    delay_at_far: dict[str, DelayAtFalseAlarmRate] = field(default_factory=dict)
    roc: dict[str, RocCurve] = field(default_factory=dict, repr=False)
    result: SimulationResult | None = field(default=None, repr=False)

    @property
    def attack(self) -> Attack | None:
        """The measured attack (the scenario's first; None without an attack)."""
        return self.attacks[0] if self.attacks else None

    @property
    def attacked(self) -> str | None:
        """The measured attack's subsystem."""
        return None if self.attack is None else self.attack.subsystem

    @property
    def detection_time(self) -> float:
        """Detection time of the attacked subsystem's test (``nan``: none)."""
        return math.nan if self.attacked is None else self.detections[self.attacked].time

    @property
    def detection_delay(self) -> float:
        """``detection_time - start`` (``nan``: no alarm, or in alarm at the start)."""
        a = self.attack
        return math.nan if a is None else self.detections[a.subsystem].time - a.start

    @property
    def detection_note(self) -> str:
        """``detected``, ``no alarm``, ``already in alarm at attack start`` or
        ``no attack``."""
        return "no attack" if self.attacked is None else self.detections[self.attacked].note

    @property
    def false_alarms(self) -> int:
        """False alarms (up-crossings before the attack) summed over the local tests."""
        return sum(d.false_alarms for d in self.detections.values())

    def to_dict(self) -> dict[str, Any]:
        """The design's entry of ``retro-lmi simulate --json`` (JSON-safe: ``nan`` is
        ``None``)."""
        entry: dict[str, Any] = {"topology": [[t, list(c)] for t, c in self.topology],
                                 "alarms": self.alarms}
        if self.attack is None:
            entry["detection_delay"] = None
            entry["detection_note"] = "no attack"
            return entry
        found = self.detections
        entry["detection_times"] = {k: _json_float(v.time) for k, v in found.items()}
        entry["detection_notes"] = {k: v.note for k, v in found.items()}
        entry["gamma"] = {k: v.tolist() for k, v in self.gamma.items()}
        entry["detection_delay"] = _json_float(self.detection_delay)
        entry["detection_note"] = self.detection_note
        entry["false_alarms"] = {k: {"count": v.false_alarms,
                                     "first_time": _json_float(v.first_false_alarm)}
                                 for k, v in found.items()}
        entry["peak_deviation_healthy"] = self.peak_deviation_healthy
        entry["residual_final"] = self.residual_final
        if self.delay_at_far:
            entry["delay_at_far"] = {test: {
                "threshold": r.threshold,
                "false_alarms_per_hour": r.achieved_per_hour,
                "median_delay": _json_float(r.median_delay),
                "detected_fraction": r.detected_fraction,
                "runs_in_alarm_at_start": r.in_alarm_at_start}
                for test, r in self.delay_at_far.items()}
            entry["far_calibration"] = {test: r.calibration.to_dict()
                                        for test, r in self.delay_at_far.items()
                                        if r.calibration is not None}
        if self.roc:
            entry["roc"] = {test: c.to_dict() for test, c in self.roc.items()}
        return entry

    def roc_records(self) -> list[dict[str, Any]]:
        """Per test with an ROC curve: the delay at the calibrated threshold and the
        ROC point there (detection probability within the horizon, false alarms per
        hour, both with their 95 % intervals)."""
        out = []
        for test, c in self.roc.items():
            far = self.delay_at_far.get(test)
            if far is None:
                continue
            p = c.at(far.threshold)
            out.append({"design": self.design, "attacked": self.attacked, "test": test,
                        "threshold": far.threshold, "median_delay": far.median_delay,
                        "horizon": c.horizon,
                        "detection_probability": p.detection_probability,
                        "pd_ci": p.pd_ci, "false_alarms_per_hour": p.false_alarms_per_hour,
                        "far_ci": p.far_ci, "false_alarms": p.false_alarms})
        return out

    def record(self) -> dict[str, Any]:
        """The row of :meth:`Comparison.to_frame` (numbers; ``nan`` where undefined)."""
        a = self.attacked
        rec: dict[str, Any] = {
            "design": self.design,
            "attacked": a,
            "attack": ", ".join(x.label for x in self.attacks),
            "detection_time": self.detection_time,
            "detection_delay": self.detection_delay,
            "detection_note": self.detection_note,
            "gamma": (float(np.linalg.norm(self.gamma[a])) if a is not None else math.nan),
            "peak_deviation_healthy": (max(self.peak_deviation_healthy.values(), default=0.0)
                                       if a is not None else math.nan),
            "false_alarms": self.false_alarms,
        }
        for test, r in self.delay_at_far.items():
            key = "delay_at_far" if test == "normalized" else f"delay_at_far_{test}"
            rec[key] = r.median_delay
        return rec


@dataclass
class Comparison:
    """What :func:`compare_designs` found: one :class:`ComparisonRow` per (design,
    attack scenario), designs in the order given, scenarios in order within each.

    Attributes
    ----------
    system : str
        The network's name.
    t_end, dt, threshold : float
    designs : tuple of str
    rows : list of ComparisonRow
    noise : dict
    far : float or None
        False alarms per hour of the Monte Carlo delays (None: not measured).
    runs, seed : int
    calibration_seconds : float
        Seconds of noise-only simulation that calibrate each threshold for ``far``.
    notes : list of str
        What the numbers depend on beyond the settings (e.g. a calibration shorter
        than the mean time between false alarms).
    start : dict
        ``x0``, ``e0`` (``{id: [..]}``), ``arm_after`` and ``gamma`` (the
        normalisation) of the runs.
    after_cut : {"separate", "unchanged"}
        The detection unit after a cut (see :class:`~retro_lmi.timedomain.simulate.Simulator`).
    roc : bool
        The rows hold ROC curves (:attr:`ComparisonRow.roc`).
    roc_horizon : float or None
        Their detection window as given (None: up to ``t_end``).
    time_base : {"continuous", "discrete"}
    sample_period : float or None
        The network's sampling period (discrete time: ``dt`` is then that period and
        every time a sample's).
    """

    system: str
    t_end: float
    dt: float
    threshold: float
    designs: tuple[str, ...]
    rows: list[ComparisonRow]
    noise: dict[str, Any] = field(default_factory=dict)
    far: float | None = None
    runs: int = 10
    seed: int = 0
    calibration_seconds: float = 3600.0
    notes: list[str] = field(default_factory=list)
    start: dict[str, Any] = field(default_factory=dict)
    after_cut: str = "separate"
    roc: bool = False
    roc_horizon: float | None = None
    time_base: str = "continuous"
    sample_period: float | None = None

    def row(self, design: str, attacked: str | None = None) -> ComparisonRow:
        """The row of ``design`` under the attack on ``attacked`` (default: the first
        scenario)."""
        for r in self.rows:
            if r.design == design and (attacked is None or r.attacked == attacked):
                return r
        raise KeyError(f"no row for design {design!r}"
                       + ("" if attacked is None else f" attacked at {attacked!r}"))

    def records(self) -> list[dict[str, Any]]:
        """The rows of :meth:`to_frame` as dicts."""
        return [r.record() for r in self.rows]

    def to_dict(self) -> dict[str, Any]:
        """Everything as JSON-safe values: the settings and, per row, ``design``,
        ``attacked``, ``attack`` and the entry of ``retro-lmi simulate --json``
        (with ROC curves also ``roc`` and ``roc_horizon``)."""
        extra = {"roc": True, "roc_horizon": self.roc_horizon} if self.roc else {}
        return {"system": self.system, "t_end": self.t_end, "dt": self.dt,
                "time_base": self.time_base, "sample_period": self.sample_period,
                "threshold": self.threshold, "designs": list(self.designs),
                "noise": dict(self.noise), "far": self.far, "runs": self.runs,
                "seed": self.seed, "calibration_seconds": self.calibration_seconds,
                "after_cut": self.after_cut, "notes": list(self.notes), **self.start,
                "rows": [{"design": r.design, "attacked": r.attacked,
                          "attack": [a.label for a in r.attacks], **r.to_dict()}
                         for r in self.rows], **extra}

    def to_frame(self) -> Any:
        """One row per (design, attacked subsystem) as a pandas DataFrame (needs pandas).

        Columns: ``design``, ``attacked``, ``attack``, ``detection_time``,
        ``detection_delay``, ``detection_note``, ``gamma`` (``||gamma_i||`` of the
        attacked subsystem's test), ``peak_deviation_healthy`` (the largest over the
        healthy subsystems), ``false_alarms`` (summed over the local tests) and, with
        ``far``, ``delay_at_far`` (median, normalised test), ``delay_at_far_chi2`` and
        ``delay_at_far_cusum``.
        """
        try:
            import pandas as pd
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_frame needs pandas (pip install pandas)") from None
        return pd.DataFrame(self.records())

    def _table(self) -> tuple[list[str], list[list[str]]]:
        def num(x: Any) -> str:
            return "-" if x is None or (isinstance(x, float) and math.isnan(x)) else \
                f"{x:.4g}" if isinstance(x, float) else str(x)

        recs = self.records()
        cols = ["design", "attacked", "detection_delay", "gamma", "peak_deviation_healthy",
                "false_alarms"] + (["delay_at_far"] if self.far is not None else [])
        return cols, [[num(rec.get(c)) for c in cols] for rec in recs]

    def __repr__(self) -> str:
        cols, body = self._table()
        width = [max(len(c), *(len(r[k]) for r in body)) for k, c in enumerate(cols)]
        head = (f"Comparison({self.system or 'system'}: {len(self.designs)} design(s), "
                f"{len(self.rows)} row(s), t_end {self.t_end:g} s, dt {self.dt:g} s, "
                f"threshold {self.threshold:g}"
                + (f", {self.far:g} false alarms/h (calibrated on "
                   f"{self.calibration_seconds:g} s of noise)" if self.far is not None
                   else "") + ")")
        lines = [head] + ["  " + "  ".join(v.ljust(w) for v, w in zip(r, width, strict=True))
                          for r in [cols, *body]]
        lines += [f"  note: {n}" for n in self.notes]
        if self.roc:
            lines += ["  " + line for line in self.roc_table().splitlines()]
        return "\n".join(line.rstrip() for line in lines)

    def roc_table(self) -> str:
        """The ROC summary as text: per design, attacked subsystem and test, the
        median delay at the calibrated threshold, the detection probability within
        the horizon there and the achieved false-alarm rate, with 95 % intervals
        (empty without ROC curves)."""
        recs = [rec for r in self.rows for rec in r.roc_records()]
        if not recs:
            return ""

        def num(x: float) -> str:
            return f"{x:.3g}" if math.isfinite(x) else "-"

        cols = ["design", "attacked", "test", "delay_at_far", "Pd (95% CI)",
                "FA/h (95% CI)"]
        body = [[rec["design"], str(rec["attacked"]), rec["test"], num(rec["median_delay"]),
                 f"{rec['detection_probability']:.2f} ({rec['pd_ci'][0]:.2f}-"
                 f"{rec['pd_ci'][1]:.2f})",
                 f"{num(rec['false_alarms_per_hour'])} ({num(rec['far_ci'][0])}-"
                 f"{num(rec['far_ci'][1])})"] for rec in recs]
        width = [max(len(c), *(len(r[k]) for r in body)) for k, c in enumerate(cols)]
        horizons = sorted({rec["horizon"] for rec in recs})
        head = (f"ROC at the calibrated thresholds ({self.far:g} false alarms/h target; "
                f"Pd within {', '.join(f'{h:g}' for h in horizons)} s of the attack start)")
        return "\n".join([head] + ["  ".join(v.ljust(w) for v, w in
                                             zip(r, width, strict=True)).rstrip()
                                   for r in [cols, *body]])

    def plot_roc(self, *, attacked: str | None = None) -> Any:
        """The ROC curves (matplotlib, pyplot-free): a panel per test, a line per
        design; see :func:`retro_lmi.timedomain.figures.plot_roc`."""
        return plot_roc(self, attacked=attacked)

    def _repr_html_(self) -> str:
        cols, body = self._table()
        esc = html.escape
        cap = esc(f"{self.system or 'system'}: t_end {self.t_end:g} s, dt {self.dt:g} s, "
                  f"threshold {self.threshold:g}")
        head = "".join(f"<th>{esc(c)}</th>" for c in cols)
        rows = "".join("<tr>" + "".join(f"<td>{esc(v)}</td>" for v in r) + "</tr>"
                       for r in body)
        return (f"<table><caption>{cap}</caption><thead><tr>{head}</tr></thead>"
                f"<tbody>{rows}</tbody></table>")

    def plot(self, kind: str | None = None, *, attacked: str | None = None) -> Any:
        """A figure (matplotlib, pyplot-free).

        Parameters
        ----------
        kind : {"residuals", "delays"}, optional
            ``residuals``: a panel per design, the normalised residuals of the scenario
            on ``attacked``, threshold and detections (needs ``keep_results=True``);
            ``delays``: the detection delay per attacked subsystem and design.
            Default: ``residuals`` when the rows hold their trajectories.
        attacked : str, optional
            The scenario of the ``residuals`` figure (default the first).

        Returns
        -------
        matplotlib.figure.Figure
        """
        return plot_comparison(self, kind, attacked=attacked)
