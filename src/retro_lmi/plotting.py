"""Figures of simulation results (matplotlib, headless-safe).

Every function takes ``ax=None`` (a new figure is made) and returns the Figure; none
calls ``plt.show()``. The Agg backend is used when no display is configured.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .simulate import SimulationResult

__all__ = ["plot_outputs", "plot_residuals", "save_figure"]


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
    >>> from retro_lmi.simulate import simulate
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
    >>> from retro_lmi.simulate import simulate, disconnect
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


def save_figure(fig: Any, path: Any, *, formats: Sequence[str] | None = None) -> list[str]:
    """Save a figure (to ``path``, or to ``path`` with each suffix of ``formats``).

    Returns
    -------
    list of str
        The files written.
    """
    from pathlib import Path

    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    targets = [p] if not formats else [p.with_suffix("." + f.lstrip(".")) for f in formats]
    for t in targets:
        fig.savefig(t, dpi=150)
    return [str(t) for t in targets]
