"""Figures (matplotlib, headless-safe): simulation results, and the report's coupling
graph, error spectra and attack residuals.

The simulation plots take ``ax=None`` (a new figure is made); every function returns
the Figure and none calls ``plt.show()``: figures are made without pyplot, so they
work without a display. :func:`figure_png` gives a figure's PNG bytes.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from .exceptions import InvalidOptionError
from .system import Network
from .timedomain.simulate import SimulationResult

if TYPE_CHECKING:
    from .timedomain.compare import Comparison

__all__ = [
    "figure_png",
    "plot_attack_residuals",
    "plot_comparison",
    "plot_coupling_graph",
    "plot_error_spectra",
    "plot_outputs",
    "plot_residuals",
    "plot_roc",
    "save_figure",
]

#: One attacked subsystem's curve of one design: time, statistic, detection time.
Curve = tuple[NDArray[np.float64], NDArray[np.float64], float | None]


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


# ------------------------------------------------------------ report figures
def figure_png(fig: Any) -> bytes:
    """A figure as PNG bytes (100 dpi, no software tag: the same figure gives the same
    bytes).

    Parameters
    ----------
    fig : matplotlib.figure.Figure

    Returns
    -------
    bytes
    """
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100, metadata={"Software": None})
    return buf.getvalue()


def _figure(w: float, h: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def _layout(network: Network) -> dict[str, tuple[float, float]]:
    import networkx as nx

    g = nx.Graph()
    g.add_nodes_from(range(network.N))
    g.add_edges_from(network.graph.to_undirected().edges())
    if network.N == 1:
        return {network.ids[0]: (0.0, 0.0)}
    if nx.is_tree(g) and network.N <= 200:
        # a radial feeder reads best as a tree: depth down, spread across
        root = 0
        depth = nx.single_source_shortest_path_length(g, root)
        levels: dict[int, list[int]] = {}
        for node in nx.dfs_preorder_nodes(g, root):
            levels.setdefault(depth[node], []).append(node)
        pos = {}
        for d, nodes in levels.items():
            for k, node in enumerate(nodes):
                pos[node] = (float(d), (len(nodes) - 1) / 2 - k)
    elif network.N <= 60:
        pos = nx.kamada_kawai_layout(g)
    else:
        pos = nx.spring_layout(g, seed=0)
    return {network.ids[k]: (float(p[0]), float(p[1])) for k, p in pos.items()}


def plot_coupling_graph(network: Network) -> Any:
    """The coupling graph: an arrow j -> i where M_ij is nonzero (a plain line for a
    symmetric pair); a radial feeder drawn as a tree, other graphs with a networkx
    layout (Kamada-Kawai up to 60 subsystems, a seeded spring layout above).

    Parameters
    ----------
    network : Network

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> len(plot_coupling_graph(radial_feeder(3)).axes)
    1
    """
    from matplotlib.collections import LineCollection

    pos = _layout(network)
    n = network.N
    ys = [p[1] for p in pos.values()]
    xs = [p[0] for p in pos.values()]
    span = (max(ys) - min(ys)) / max(1e-9, max(xs) - min(xs), max(ys) - min(ys)) if ys else 0
    fig = _figure(7.0, float(np.clip(1.4 + 4.5 * span, 1.8, 5.5)))
    ax = fig.add_subplot()
    ids = network.ids
    edges = [(ids[j], ids[i]) for j, i in network.graph.edges()]
    eset = set(edges)
    plain = [(a, b) for a, b in edges if (b, a) in eset and a < b]
    one_way = [(a, b) for a, b in edges if (b, a) not in eset]
    if plain:
        ax.add_collection(LineCollection([[pos[a], pos[b]] for a, b in plain],
                                         colors="0.35", linewidths=1.2, zorder=1))
    if one_way and n <= 100:
        for a, b in one_way:
            ax.annotate("", xy=pos[b], xytext=pos[a], zorder=1,
                        arrowprops={"arrowstyle": "-|>", "color": "0.35", "lw": 1.2,
                                    "shrinkA": 11, "shrinkB": 11})
    elif one_way:
        ax.add_collection(LineCollection([[pos[a], pos[b]] for a, b in one_way],
                                         colors="0.35", linewidths=0.8, zorder=1))
    xy = np.array([pos[k] for k in ids]) if ids else np.zeros((0, 2))
    sizes = 500 if n <= 30 else max(20, 4000 // n)
    ax.scatter(xy[:, 0], xy[:, 1], s=sizes, c="#4c78a8", edgecolors="white", zorder=2)
    if n <= 40:
        for k in ids:
            ax.text(*pos[k], k, ha="center", va="center", color="white", fontsize=8,
                    fontweight="bold", zorder=3)
    pad = 0.5
    if n:
        ax.set_xlim(xy[:, 0].min() - pad, xy[:, 0].max() + pad)
        ax.set_ylim(xy[:, 1].min() - pad, xy[:, 1].max() + pad)
    ax.set_aspect("equal", adjustable="box")
    ax.set_axis_off()
    kind = "symmetric" if network.is_symmetric else "directed"
    ax.set_title(f"coupling graph ({n} subsystems, {kind}; "
                 f"{'arrow j -> i: w_j enters v_i' if one_way else 'lines: both ways'})",
                 fontsize=9)
    return fig


def plot_error_spectra(panels: Sequence[tuple[str, NDArray[np.complex128]]],
                       n_subsets: int) -> Any:
    """Error-dynamics eigenvalues, one panel per design; points with ``Re >= 0`` red.

    Parameters
    ----------
    panels : sequence of (str, complex array)
        ``(design name, eigenvalues over all plotted sub-networks)``.
    n_subsets : int
        How many sub-networks the eigenvalues come from (in the title).

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> fig = plot_error_spectra([("zero", np.array([-1.0 + 1j, -1.0 - 1j]))], 1)
    >>> len(fig.axes)
    1
    """
    cols = 2 if len(panels) > 1 else 1
    nrows = math.ceil(len(panels) / cols)
    fig = _figure(10.0 if cols == 2 else 6.0, 3.6 * nrows)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    for ax, (name, e) in zip(axes, panels, strict=False):
        if e.size:
            stable = e.real < 0
            ax.scatter(e.real[stable], e.imag[stable], s=9, alpha=0.45, c="#4c78a8",
                       edgecolors="none", label="Re < 0")
            if np.any(~stable):
                ax.scatter(e.real[~stable], e.imag[~stable], s=14, c="#d62728",
                           edgecolors="none", label="Re >= 0")
            ax.axvline(0.0, color="k", lw=0.8)
            ax.axhline(0.0, color="0.7", lw=0.5)
            ax.legend(fontsize=7, loc="upper left")
            ax.set_title(f"{name}: rightmost Re = {e.real.max():.4g}", fontsize=9)
        else:
            ax.set_title(f"{name}: no eigenvalues (all ill-posed)", fontsize=9)
        ax.set_xlabel("Re")
        ax.set_ylabel("Im")
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    fig.suptitle(f"error-dynamics eigenvalues over {n_subsets:,} sub-networks",
                 fontsize=10)
    return fig


#: Colour and line style of each design in the residual figure (conventional and
#: naive often coincide: the naive line is dashed over the conventional one).
RESIDUAL_STYLES = {"zero": ("#7f7f7f", "-"), "conventional": ("#1f77b4", "-"),
                   "naive": ("#2ca02c", "--"), "retrofit": ("#d62728", "-")}


def plot_attack_residuals(curves: Mapping[str, Mapping[str, Curve]],
                          attacks: Mapping[str, str], *, threshold: float,
                          attack_start: float, designs: Sequence[str] | None = None) -> Any:
    """The attacked subsystem's normalised residual under each attack, one line per
    design, with the threshold, the attack start and the detection times.

    Parameters
    ----------
    curves : mapping
        ``{attacked id: {design: (t, statistic, detection time or None)}}``; one panel
        per id.
    attacks : mapping
        ``{attacked id: attack label}`` (the panel titles).
    threshold : float
        Drawn dashed.
    attack_start : float
        Drawn dotted.
    designs : sequence of str, optional
        The designs to draw, in legend order (default: ``zero`` and ``retrofit``);
        each panel's legend names the designs drawn in it.

    Returns
    -------
    matplotlib.figure.Figure

    Examples
    --------
    >>> t = np.linspace(0.0, 2.0, 5)
    >>> fig = plot_attack_residuals({"s1": {"zero": (t, t, 1.5)}}, {"s1": "s1:r[0]"},
    ...                             threshold=0.95, attack_start=1.0)
    >>> len(fig.axes)
    1
    """
    shown = list(curves)
    order = list(designs) if designs is not None else ["zero", "retrofit"]
    cols = 2 if len(shown) > 1 else 1
    nrows = math.ceil(len(shown) / cols)
    fig = _figure(10.0 if cols == 2 else 6.0, 2.8 * nrows)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    for ax, sid in zip(axes, shown, strict=False):
        for name in order:
            if name not in curves[sid]:
                continue
            colour, ls = RESIDUAL_STYLES.get(name, ("#9467bd", "-"))
            t, s, td = curves[sid][name]
            ax.plot(t, s, color=colour, ls=ls, lw=1.4, label=f"{name} observer")
            if td is not None:
                ax.axvline(td, color=colour, ls="-.", lw=0.9)
        ax.axhline(threshold, color="k", ls="--", lw=0.9, label=f"threshold {threshold:g}")
        ax.axvline(attack_start, color="0.6", ls=":", lw=0.9)
        ax.set_title(f"attack {attacks[sid]}", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("||eps_i|| / ||gamma_i||")
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes[len(shown):]:
        ax.set_axis_off()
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
