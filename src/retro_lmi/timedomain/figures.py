"""Figures of the time domain (matplotlib, headless-safe): a run's residuals and
outputs, and the figures of a comparison (:meth:`Comparison.plot
<retro_lmi.timedomain.comparison.Comparison.plot>`, :meth:`Comparison.plot_roc
<retro_lmi.timedomain.comparison.Comparison.plot_roc>`).

The result objects of this package draw themselves with these functions, so they live
here, below :mod:`retro_lmi.plotting` (which re-exports them with the report's
figures). The plots take ``ax=None`` (a new figure is made); every function returns the
Figure and none calls ``plt.show()``: figures are made without pyplot, so they work
without a display. matplotlib is imported inside the functions.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..exceptions import InvalidOptionError

if TYPE_CHECKING:
    from .comparison import Comparison
    from .simulate import SimulationResult

__all__ = ["plot_comparison", "plot_outputs", "plot_residuals", "plot_roc"]


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _axes(ax: Any) -> tuple[Any, Any]:
    """The given axes, or a new pyplot-free Figure (works without a display)."""
    if ax is not None:
        return ax.figure, ax
    from matplotlib.figure import Figure

    fig = Figure(figsize=(7.0, 3.6), layout="constrained")
    return fig, fig.add_subplot()


def _shade(ax: Any, result: SimulationResult, subsystems: Sequence[str] | None) -> None:
    """Shade intervals where any of ``subsystems`` (default: any) is disconnected."""
    ids = set(result.ids if subsystems is None else subsystems)
    changes = list(result.topology) + [(float(result.t[-1]), ())]
    labelled = False
    for (t0, conn), (t1, _) in zip(changes[:-1], changes[1:], strict=True):
        off = sorted(ids - set(conn))
        if off and t1 > t0:
            ax.axvspan(t0, t1, color="0.85", zorder=0,
                       label=None if labelled else "disconnected: " + ", ".join(off))
            labelled = True


def plot_residuals(
    result: SimulationResult,
    *,
    subsystems: Sequence[str] | None = None,
    gamma: Mapping[str, Any] | None = None,
    threshold: float | None = None,
    detections: Mapping[str, float] | None = None,
    scale: float = 1.0,
    ax: Any = None,
    title: str | None = None,
) -> Any:
    """Residuals over time, normalised by ``gamma`` when given, with the threshold,
    the detection times and the disconnection intervals.

    Parameters
    ----------
    result : SimulationResult
    subsystems : sequence of str, optional
        Which residuals (default all).
    gamma : mapping, optional
        ``{id: gamma_i}``: plot ``scale * ||eps_i|| / ||gamma_i||``; otherwise ``eps_i``.
    threshold : float, optional
        Drawn as a dashed line.
    detections : mapping, optional
        ``{id: time}`` drawn as dash-dot lines.
    scale : float
    ax : matplotlib Axes, optional
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.timedomain.simulate import simulate
    >>> fig = plot_residuals(simulate(radial_feeder(2), None, 1.0, design="zero"))
    >>> len(fig.axes)
    1
    """
    fig, ax = _axes(ax)
    ids = list(result.ids if subsystems is None else subsystems)
    _shade(ax, result, None)
    for sid in ids:
        e = result.residual_of(sid)
        if gamma is not None:
            g = float(np.linalg.norm(np.asarray(gamma[sid], dtype=float)))
            y = scale * np.linalg.norm(e, axis=1) / g if g > 0 else np.zeros(len(e))
            ax.plot(result.t, y, label=f"{sid}")
        else:
            for j in range(e.shape[1]):
                ax.plot(result.t, e[:, j], label=f"{sid}" + (f"[{j}]" if e.shape[1] > 1
                                                             else ""))
    if threshold is not None:
        ax.axhline(threshold, color="k", ls="--", lw=1, label=f"threshold {threshold:g}")
    for sid, td in (detections or {}).items():
        if td is not None and math.isfinite(td):
            ax.axvline(td, color="k", ls="-.", lw=1)
            ax.annotate(f"{sid}: t = {td:.3g}", (td, ax.get_ylim()[1]), fontsize=8,
                        ha="left", va="top", rotation=90)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normalised residual" if gamma is not None else "residual y - y_hat")
    ax.set_title(title or f"residuals ({result.design} observer)")
    ax.legend(fontsize=8, ncol=2)
    return fig


def plot_outputs(
    result: SimulationResult,
    *,
    subsystems: Sequence[str] | None = None,
    transform: Any = None,
    ylabel: str = "output y",
    ax: Any = None,
    title: str | None = None,
) -> Any:
    """Measured outputs over time with disconnection and restoration shading.

    Parameters
    ----------
    result : SimulationResult
    subsystems : sequence of str, optional
    transform : callable, optional
        Applied to each output series (e.g. squared voltage to voltage).
    ylabel : str
    ax : matplotlib Axes, optional
    title : str, optional

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.timedomain.simulate import simulate, disconnect
    >>> res = simulate(radial_feeder(3), None, 2.0, design="zero",
    ...                events=[disconnect(["s2"], 1.0)])
    >>> fig = plot_outputs(res)
    """
    fig, ax = _axes(ax)
    _shade(ax, result, None)
    for sid in (result.ids if subsystems is None else subsystems):
        y = result.output_of(sid)
        for j in range(y.shape[1]):
            val = transform(y[:, j]) if transform is not None else y[:, j]
            ax.plot(result.t, val, label=sid + (f"[{j}]" if y.shape[1] > 1 else ""))
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title or f"outputs ({result.design} observer)")
    ax.legend(fontsize=8, ncol=2)
    return fig


def plot_comparison(comparison: Comparison, kind: str | None = None, *,
                    attacked: str | None = None) -> Any:
    """The figure of :meth:`retro_lmi.timedomain.comparison.Comparison.plot` (matplotlib,
    pyplot-free).

    Parameters
    ----------
    comparison : Comparison
    kind : {"residuals", "delays"}, optional
        See :meth:`~retro_lmi.timedomain.compare.Comparison.plot`.
    attacked : str, optional
        The scenario of the ``residuals`` figure (default the first).

    Returns
    -------
    matplotlib.figure.Figure
    """
    from matplotlib.figure import Figure

    kind = kind or ("residuals" if comparison.rows and all(r.result is not None
                                                     for r in comparison.rows) else "delays")
    if kind == "residuals":
        return _plot_comparison_residuals(comparison, attacked)
    if kind != "delays":
        raise InvalidOptionError(f"plot kind {kind!r}: use residuals or delays")
    fig = Figure(figsize=(7.5, 3.6), layout="constrained")
    ax = fig.add_subplot()
    targets = list(dict.fromkeys(r.attacked for r in comparison.rows if r.attacked))
    width = 0.8 / max(len(comparison.designs), 1)
    for k, d in enumerate(comparison.designs):
        ys = [next((r.detection_delay for r in comparison.rows if r.design == d
                    and r.attacked == sid), math.nan) for sid in targets]
        ax.bar(np.arange(len(targets)) + k * width, ys, width, label=d)
    ax.set_xticks(np.arange(len(targets)) + width * (len(comparison.designs) - 1) / 2,
                  targets)
    ax.set_xlabel("attacked subsystem")
    ax.set_ylabel("detection delay [s]")
    ax.set_title(f"detection delay at threshold {comparison.threshold:g}")
    ax.legend(fontsize=8)
    return fig


def _plot_comparison_residuals(comparison: Comparison, attacked: str | None) -> Any:
    from matplotlib.figure import Figure

    first = comparison.rows[0].attacked if comparison.rows and attacked is None else attacked
    rows = [r for r in comparison.rows if r.attacked == first]
    if not rows or any(r.result is None for r in rows):
        raise InvalidOptionError("plot('residuals') needs the trajectories: run "
                                 "compare_designs with keep_results=True")
    fig = Figure(figsize=(7.5, 3.2 * len(rows)), layout="constrained")
    axes = fig.subplots(len(rows), 1, squeeze=False)[:, 0]
    for ax, r in zip(axes, rows, strict=True):
        a = r.attack
        scale = 1.0 / abs(a.amplitude) if a is not None and a.amplitude else 1.0
        assert r.result is not None
        plot_residuals(r.result, gamma=r.gamma or None, scale=scale,
                       threshold=comparison.threshold if r.gamma else None,
                       detections={k: v.time for k, v in r.detections.items()
                                   if math.isfinite(v.time)},
                       ax=ax, title=f"{r.design} observer")
    return fig


def plot_roc(comparison: Comparison, *, attacked: str | None = None) -> Any:
    """ROC curves of a comparison: a panel per test, a line per design, false alarms
    per hour on a log x axis and the detection probability within the horizon on y,
    each point with its 95 % intervals; the calibrated threshold of each design
    marked. A threshold without a false alarm in the calibration is drawn at the
    upper end of its interval (an open marker: the rate is below it).

    Parameters
    ----------
    comparison : Comparison
        Made with ``far`` and ``roc`` (:func:`retro_lmi.timedomain.compare.compare_designs`).
    attacked : str, optional
        The scenario (default the first with ROC curves).

    Returns
    -------
    matplotlib.figure.Figure
    """
    rows = [r for r in comparison.rows if r.roc]
    if not rows:
        raise InvalidOptionError("plot_roc needs ROC curves: run compare_designs with far "
                                 "and roc=True")
    target = rows[0].attacked if attacked is None else attacked
    rows = [r for r in rows if r.attacked == target]
    if not rows:
        raise InvalidOptionError(f"no ROC curves for an attack on {target!r}")
    tests = list(dict.fromkeys(t for r in rows for t in r.roc))
    fig = _figure(4.0 * len(tests), 3.6)
    axes = fig.subplots(1, len(tests), squeeze=False)[0]
    for ax, test in zip(axes, tests, strict=True):
        for k, r in enumerate(rows):
            if test not in r.roc:
                continue
            c = r.roc[test]
            colour = f"C{k}"
            far = np.array([p.false_alarms_per_hour for p in c.points])
            hi = np.array([p.far_ci[1] for p in c.points])
            x = np.where(far > 0, far, hi)
            pd = np.array([p.detection_probability for p in c.points])
            ax.plot(x[far > 0], pd[far > 0], color=colour, lw=1.3, marker="o", ms=3,
                    ls=("-", "--", ":", "-.")[k % 4], label=r.design)
            ax.scatter(x[far == 0], pd[far == 0], s=16, facecolors="none",
                       edgecolors=colour)
            if test in r.delay_at_far:
                p = c.at(r.delay_at_far[test].threshold)
                px = p.false_alarms_per_hour if p.false_alarms else p.far_ci[1]
                ax.errorbar([px], [p.detection_probability],
                            yerr=[[p.detection_probability - p.pd_ci[0]],
                                  [p.pd_ci[1] - p.detection_probability]],
                            xerr=[[px - p.far_ci[0]], [p.far_ci[1] - px]],
                            fmt="*", ms=10, color=colour, capsize=2)
        if comparison.far is not None:
            ax.axvline(comparison.far, color="0.5", ls=":", lw=0.9,
                       label=f"target {comparison.far:g}/h")
        ax.set_xscale("log")
        ax.set_ylim(-0.03, 1.03)
        ax.set_xlabel("false alarms per hour")
        ax.set_ylabel("detection probability")
        horizon = next(r.roc[test].horizon for r in rows if test in r.roc)
        ax.set_title(f"{test} (within {horizon:g} s)", fontsize=9)
        ax.legend(fontsize=7, loc="lower right")
    fig.suptitle(f"ROC, attack on {target} (star: calibrated threshold, 95 % intervals)",
                 fontsize=10)
    return fig
