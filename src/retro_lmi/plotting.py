"""Figures (matplotlib, headless-safe): the report's coupling graph, error spectra and
attack residuals, and the figures of the time domain (simulation results and
comparisons, from :mod:`retro_lmi.timedomain.figures`, re-exported here).

Every function returns the Figure and none calls ``plt.show()``: figures are made
without pyplot, so they work without a display. :func:`figure_png` gives a figure's PNG
bytes, :func:`save_figure` writes it.
"""

from __future__ import annotations

import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .system import Network
from .timedomain.figures import plot_comparison as plot_comparison
from .timedomain.figures import plot_outputs as plot_outputs
from .timedomain.figures import plot_residuals as plot_residuals
from .timedomain.figures import plot_roc as plot_roc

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
