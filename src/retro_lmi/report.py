"""Self-contained reports of one system: Assumption 1, the four designs, spectra,
residuals and provenance, as one offline HTML file or Markdown with PNG files.

:func:`build_report` computes every section into a :class:`Report` (figures are kept
as PNG bytes); :func:`write_report` renders it with the package's jinja2 templates
(``templates/report.html.j2``, ``templates/report.md.j2``). The HTML embeds its
figures as base64 ``data:`` URIs and its CSS inline: it needs no server, no network
and no JavaScript.

Sections
--------
``network``
    Name, size, coupling graph (drawn with networkx layouts and matplotlib).
``assumption1``
    :func:`~retro_lmi.resilience.check_assumption1` (``exact`` for ``N <= 40``).
``designs``
    ``zero``, ``conventional`` (structured LMI), ``naive`` (only for ``N <= 10``) and
    ``retrofit`` (Riccati, ``Q = R = 1``), or the given gains as conventional (eq. 2)
    and retrofit (eq. 6) gains; each verified over the sub-networks with
    :func:`~retro_lmi.verify.verify_gains`. A design that fails is a row with its
    error message.
``spectra``
    Error-dynamics eigenvalues of each design over (at most
    :data:`SPECTRA_MAX_SUBSETS`) sub-networks.
``residuals``
    Normalised residual of the attacked subsystem under a unit step attack on its
    first reference (or measurement), for each of the first
    :data:`RESIDUAL_MAX_SUBSYSTEMS` subsystems, with detection delays.
``provenance``
    Command line, date, package versions.
"""

from __future__ import annotations

import base64
import io
import itertools
import logging
import math
import os
import platform
import tempfile
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import metadata, resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import subsets as _subsets
from .io import check_gains
from .kernels import closed_loop_batches
from .resilience import Assumption1Report, check_assumption1
from .system import Network

__all__ = [
    "DesignRow",
    "Report",
    "ResidualRow",
    "build_report",
    "render_report",
    "write_report",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FloatArray = NDArray[np.float64]
Format = Literal["html", "md"]

#: The exact Assumption 1 check is used up to this N (``auto`` above).
EXACT_UP_TO = 40
#: The naive design (``2^N - 1`` LMIs) is run only up to this N.
NAIVE_UP_TO = 10
#: At most this many sub-networks enter the eigenvalue maps.
SPECTRA_MAX_SUBSETS = 2000
#: Residual step responses for at most this many attacked subsystems.
RESIDUAL_MAX_SUBSYSTEMS = 6
#: Threshold of the normalised residual test.
THRESHOLD = 0.95
#: Attack start time (s) and simulation step (s) of the residual section.
ATTACK_START_S = 1.0
DT_S = 0.01
#: Packages whose versions the provenance section lists.
VERSION_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "control", "networkx",
                    "matplotlib", "pandapower", "jinja2")
SECTION_IDS = ("network", "assumption1", "designs", "spectra", "residuals", "provenance")
DESIGN_ORDER = ("zero", "conventional", "naive", "retrofit")


# ----------------------------------------------------------------------- results
@dataclass
class DesignRow:
    """One design in the comparison table.

    Attributes
    ----------
    name : str
        ``zero``, ``conventional``, ``naive`` or ``retrofit``.
    label : str
        How it was obtained (e.g. ``"structured LMI"``, ``"given gains, eq. 6"``).
    status : str
        ``ok``, ``failed`` or ``skipped``.
    message : str
        The error (``failed``) or the reason (``skipped``).
    worst_abscissa, full_abscissa : float or None
        Spectral abscissa of the error dynamics: worst over all sub-networks, and of
        the full network.
    worst_subset : list of str
    n_unstable, subsets_checked : int or None
        Unstable sub-networks among those checked.
    n_lmis, n_riccati : int or None
    seconds : float or None
        Synthesis time (None for given gains).
    local_abscissa : float or None
        Retrofit: slowest ``A_i + H_i C_i``.
    notes : list of str
    gains : dict or None
        ``{id: H_i}`` (not rendered).
    """

    name: str
    label: str
    status: str = "ok"
    message: str = ""
    worst_abscissa: float | None = None
    worst_subset: list[str] = field(default_factory=list)
    full_abscissa: float | None = None
    n_unstable: int | None = None
    subsets_checked: int | None = None
    n_lmis: int | None = None
    n_riccati: int | None = None
    seconds: float | None = None
    local_abscissa: float | None = None
    notes: list[str] = field(default_factory=list)
    gains: dict[str, FloatArray] | None = field(default=None, repr=False)

    @property
    def ok(self) -> bool:
        return self.status == "ok"

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (without the gains)."""
        return {"design": self.name, "label": self.label, "status": self.status,
                "message": self.message, "worst_abscissa": _finite(self.worst_abscissa),
                "worst_subset": list(self.worst_subset),
                "full_abscissa": _finite(self.full_abscissa), "n_unstable": self.n_unstable,
                "subsets_checked": self.subsets_checked, "n_lmis": self.n_lmis,
                "n_riccati": self.n_riccati, "seconds": self.seconds,
                "local_abscissa": _finite(self.local_abscissa), "notes": list(self.notes)}


@dataclass
class ResidualRow:
    """Detection of a unit step attack on one subsystem, per design.

    Attributes
    ----------
    subsystem : str
    attack : str
        The attack in command-line form (``s1:r[0]:step:1@1``).
    delay : dict
        ``{design: detection delay (s) or None (no alarm)}``.
    gamma : dict
        ``{design: ||gamma_i||}``, the DC gain from the attack to the residual.
    errors : dict
        ``{design: message}`` where the simulation could not be normalised.
    """

    subsystem: str
    attack: str
    delay: dict[str, float | None] = field(default_factory=dict)
    gamma: dict[str, float | None] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict."""
        return {"subsystem": self.subsystem, "attack": self.attack, "delay": self.delay,
                "gamma": self.gamma, "errors": self.errors}


@dataclass
class Report:
    """Everything a report shows, computed (see :func:`build_report`).

    Attributes
    ----------
    title : str
    network : dict
        ``name``, ``N``, ``states``, ``edges``, ``symmetric``, ``algebraic_loops``, ...
    assumption1 : Assumption1Report
    designs : list of DesignRow
        In the order zero, conventional, naive, retrofit.
    verification : dict
        How the designs were verified (``method``, ``subsets_total``, ``notes``).
    spectra : dict
        ``subsets_plotted``, ``subsets_family``, ``capped``, ``notes``.
    residuals : dict
        ``rows`` (list of :class:`ResidualRow`), ``designs``, ``t_end``, ``notes``.
    provenance : dict
        ``command``, ``date``, ``retro_lmi``, ``python``, ``versions``.
    figures : dict
        ``{name: PNG bytes}`` (``network``, ``spectra``, ``residuals``).
    seconds : float
    """

    title: str
    network: dict[str, Any]
    assumption1: Assumption1Report
    designs: list[DesignRow]
    verification: dict[str, Any]
    spectra: dict[str, Any]
    residuals: dict[str, Any]
    provenance: dict[str, Any]
    figures: dict[str, bytes] = field(default_factory=dict, repr=False)
    seconds: float = 0.0

    def design(self, name: str) -> DesignRow:
        """The row of one design."""
        for row in self.designs:
            if row.name == name:
                return row
        raise KeyError(name)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of every section (figures omitted)."""
        res = dict(self.residuals)
        res["rows"] = [r.to_dict() for r in self.residuals["rows"]]
        return {"title": self.title, "network": self.network,
                "assumption1": self.assumption1.to_dict(),
                "designs": [d.to_dict() for d in self.designs],
                "verification": self.verification, "spectra": self.spectra,
                "residuals": res, "provenance": self.provenance, "seconds": self.seconds}


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _error_text(exc: BaseException) -> str:
    msg = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {msg[0]}" if msg else type(exc).__name__


# --------------------------------------------------------------------- figures
def _png(fig: Any) -> bytes:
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


def _network_figure(network: Network) -> bytes:
    """The coupling graph: an arrow j -> i where M_ij is nonzero (a plain line for a
    symmetric pair)."""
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
    return _png(fig)


# ------------------------------------------------------------------- sections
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
        "ids": list(network.ids[:30]),
        "ids_more": max(0, network.N - 30),
        "has_references": any(s.m > 0 for s in network.subsystems),
    }


def _row_from_verification(row: DesignRow, ver: Any, key: str) -> None:
    r = ver[key]
    row.worst_abscissa = r.worst_abscissa
    row.worst_subset = list(r.worst_subset)
    row.full_abscissa = r.full_abscissa
    row.n_unstable = r.n_unstable
    row.subsets_checked = r.subsets_checked
    if key == "retrofit" and r.local_abscissa:
        row.local_abscissa = max(r.local_abscissa.values())
        if r.theorem_max_error is not None:
            row.notes.append(f"retrofit spectrum theorem: largest relative mismatch "
                             f"{r.theorem_max_error:.1e}")


def _verify_row(network: Network, row: DesignRow, key: str) -> Any:
    """Verify ``row.gains`` as ``key`` (zero / conventional (eq. 2) / retrofit)."""
    from .verify import verify_gains

    assert row.gains is not None
    try:
        ver = verify_gains(network, row.gains, designs=(key,))
    except Exception as exc:  # noqa: BLE001 - a report shows every failure as a row
        row.status, row.message = "failed", "verification: " + _error_text(exc)
        return None
    _row_from_verification(row, ver, key)
    return ver


def _designs_section(network: Network, gains: Mapping[str, ArrayLike] | None
                     ) -> tuple[list[DesignRow], dict[str, Any]]:
    from .observers.designs import (
        conventional_design,
        naive_design,
        retrofit_design,
        zero_design,
    )

    N = network.N
    rows: list[DesignRow] = []
    given = None if gains is None else {k: np.asarray(v, dtype=float) for k, v in gains.items()}

    def synthesise(row: DesignRow, make: Any) -> None:
        t0 = time.perf_counter()
        try:
            d = make()
        except Exception as exc:  # noqa: BLE001 - a report shows every failure as a row
            row.status, row.message = "failed", _error_text(exc)
            row.seconds = time.perf_counter() - t0
            return
        row.gains = d.gains
        row.seconds = d.seconds
        row.n_lmis, row.n_riccati = d.n_lmis, d.n_riccati
        row.notes.extend(d.notes)

    zero = DesignRow("zero", "H_i = 0 (no error feedback)")
    synthesise(zero, lambda: zero_design(network))
    rows.append(zero)

    if given is None:
        conv = DesignRow("conventional", "structured LMI on the full network, eq. 2")
        synthesise(conv, lambda: conventional_design(network, method="structured"))
    else:
        conv = DesignRow("conventional", "given gains in eq. 2", gains=given, n_lmis=0,
                         n_riccati=0, notes=["gains read from the gains file"])
    rows.append(conv)

    total = _subsets.total_subsets(N)
    naive = DesignRow("naive", "one LMI per sub-network, eq. 2")
    if N <= NAIVE_UP_TO:
        synthesise(naive, lambda: naive_design(network, subsets="all",
                                               max_subsystems=NAIVE_UP_TO))
    else:
        naive.status = "skipped"
        naive.message = f"skipped: 2^N - 1 = {total:,} LMIs (N = {N} > {NAIVE_UP_TO})"
        naive.n_lmis = total
    rows.append(naive)

    if given is None:
        retro = DesignRow("retrofit", "local Riccati gains (Q = R = 1), eq. 6")
        synthesise(retro, lambda: retrofit_design(network, method="riccati", Q=1.0, R=1.0))
    else:
        retro = DesignRow("retrofit", "given gains in eq. 6", gains=given, n_lmis=0,
                          n_riccati=0, notes=["gains read from the gains file"])
    rows.append(retro)

    method, notes = None, []
    for row in rows:
        if row.gains is None:
            continue
        key = {"zero": "zero", "conventional": "conventional", "naive": "conventional",
               "retrofit": "retrofit"}[row.name]
        ver = _verify_row(network, row, key)
        if ver is not None:
            method = ver.method
            notes = ver.notes
    info = {
        "method": method,
        "subsets_total": total,
        "family": ("all sub-networks" if method == "brute" else
                   "strongly connected sub-networks (worst abscissa is over all subsets; "
                   "unstable counts are among those checked)"),
        "notes": list(notes),
    }
    return rows, info


def _spectra_family(network: Network, method: str | None) -> tuple[list[tuple[int, ...]],
                                                                     int | None, bool]:
    """The sub-networks whose eigenvalues are plotted: the verification family, at most
    :data:`SPECTRA_MAX_SUBSETS` of them (a seeded sample that keeps the full network)."""
    N = network.N
    if method == "brute" or (method is None and N <= 12):
        it: Any = _subsets.all_subsets(N)
        family_size: int | None = _subsets.total_subsets(N)
    else:
        it = _subsets.strongly_connected_subsets(network.graph)
        family_size = None
    pool = list(itertools.islice(it, 25 * SPECTRA_MAX_SUBSETS))
    exhausted = family_size is not None or len(pool) < 25 * SPECTRA_MAX_SUBSETS
    if family_size is None and exhausted:
        family_size = len(pool)
    full = tuple(range(N))
    if len(pool) <= SPECTRA_MAX_SUBSETS and exhausted:
        return pool, family_size, False
    rng = np.random.default_rng(0)
    rest = [s for s in pool if s != full]
    pick = rng.choice(len(rest), size=min(len(rest), SPECTRA_MAX_SUBSETS - 1), replace=False)
    chosen = sorted((rest[k] for k in pick), key=lambda s: (len(s), s)) + [full]
    return chosen, family_size, True


def _error_eigs(network: Network, family: Sequence[tuple[int, ...]],
                gains: Mapping[str, FloatArray], kind: str) -> NDArray[np.complex128]:
    """All error-dynamics eigenvalues over ``family`` (``kind`` eq2 or retrofit)."""
    from .system import block_diag
    from .verify import _stack_blocks

    Hfull = block_diag([np.asarray(gains[k], dtype=float) for k in network.ids])
    st = network.stacked
    out: list[NDArray[np.complex128]] = []
    for b in closed_loop_batches(network, family, with_output=True):
        ok = b.well_posed
        if not np.any(ok) or b.A_cl.shape[-1] == 0:
            continue
        assert b.C_cl is not None and b.x_index is not None and b.y_index is not None
        ix, iy = b.x_index[ok], b.y_index[ok]
        Acl, Ccl = b.A_cl[ok], b.C_cl[ok]
        H = Hfull[ix[:, :, None], iy[:, None, :]]
        HC = H @ Ccl
        if kind == "retrofit":
            Aloc = st["A"][ix[:, :, None], ix[:, None, :]]
            Cloc = st["C"][iy[:, :, None], ix[:, None, :]]
            HCd = H @ (Cloc - Ccl)
            E = _stack_blocks([[Acl + HC, Aloc - Acl + HCd], [HC, Aloc + HCd]])
        else:
            E = Acl + HC
        out.append(np.asarray(np.linalg.eigvals(E), dtype=complex).ravel())
    return np.concatenate(out) if out else np.zeros(0, dtype=complex)


def _spectra_section(network: Network, rows: Sequence[DesignRow], method: str | None
                     ) -> tuple[dict[str, Any], bytes | None]:
    family, family_size, capped = _spectra_family(network, method)
    panels = []
    notes: list[str] = []
    for row in rows:
        if row.gains is None:
            notes.append(f"{row.name}: no gains ({row.status}), no panel")
            continue
        try:
            eigs = _error_eigs(network, family, row.gains,
                               "retrofit" if row.name == "retrofit" else "eq2")
        except Exception as exc:  # noqa: BLE001 - a report shows every failure
            notes.append(f"{row.name}: eigenvalues failed ({_error_text(exc)})")
            continue
        panels.append((row, eigs))
    info = {
        "subsets_plotted": len(family),
        "subsets_family": family_size,
        "family": "all sub-networks" if method == "brute" or (method is None and
                                                              network.N <= 12)
        else "strongly connected sub-networks",
        "capped": capped,
        "cap": SPECTRA_MAX_SUBSETS,
        "n_eigenvalues": {row.name: int(e.size) for row, e in panels},
        "rightmost": {row.name: (float(e.real.max()) if e.size else None)
                      for row, e in panels},
        "notes": notes,
    }
    if capped:
        notes.insert(0, f"capped: {len(family):,} sub-networks plotted (a seeded sample "
                        "that keeps the full network) of "
                        + (f"{family_size:,}" if family_size is not None else
                           f"more than {25 * SPECTRA_MAX_SUBSETS:,}"))
    if not panels:
        return info, None
    cols = 2 if len(panels) > 1 else 1
    nrows = math.ceil(len(panels) / cols)
    fig = _figure(10.0 if cols == 2 else 6.0, 3.6 * nrows)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    for ax, (row, e) in zip(axes, panels, strict=False):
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
            ax.set_title(f"{row.name}: rightmost Re = {e.real.max():.4g}", fontsize=9)
        else:
            ax.set_title(f"{row.name}: no eigenvalues (all ill-posed)", fontsize=9)
        ax.set_xlabel("Re")
        ax.set_ylabel("Im")
    for ax in axes[len(panels):]:
        ax.set_axis_off()
    fig.suptitle(f"error-dynamics eigenvalues over {len(family):,} sub-networks",
                 fontsize=10)
    return info, _png(fig)


def _attack_for(network: Network, sid: str) -> Any:
    from .attacks import Attack

    s = network[sid]
    if s.m > 0:
        return Attack(sid, "r", 0, "step", 1.0, start=ATTACK_START_S)
    if s.l > 0:
        return Attack(sid, "y", 0, "step", 1.0, start=ATTACK_START_S)
    return None


def _horizon(network: Network) -> float:
    """Attack start plus about six time constants of the slowest full-network mode."""
    try:
        alpha = network.subnetwork().spectral_abscissa()
    except Exception:  # noqa: BLE001 - ill-posed full network: a default horizon
        alpha = math.nan
    span = 6.0 / -alpha if math.isfinite(alpha) and alpha < 0 else 10.0
    return ATTACK_START_S + float(np.clip(span, 5.0, 40.0))


def _residuals_section(network: Network, rows: Sequence[DesignRow]
                       ) -> tuple[dict[str, Any], bytes | None]:
    from .detect import NormalizedThreshold, detection_times, residual_dc_gain, residual_slices
    from .simulate import Simulator

    t_end = _horizon(network)
    slices = residual_slices(network)
    usable = [r for r in rows if r.gains is not None]
    notes: list[str] = []
    sims: dict[str, Any] = {}
    for r in usable:
        try:
            sims[r.name] = Simulator(network, r.gains, design=r.name, dt=DT_S)
        except Exception as exc:  # noqa: BLE001
            notes.append(f"{r.name}: cannot simulate ({_error_text(exc)})")
    targets = list(network.ids[:RESIDUAL_MAX_SUBSYSTEMS])
    if network.N > RESIDUAL_MAX_SUBSYSTEMS:
        notes.append(f"attacks on the first {RESIDUAL_MAX_SUBSYSTEMS} of {network.N} "
                     "subsystems only")
    table: list[ResidualRow] = []
    curves: dict[str, dict[str, tuple[FloatArray, FloatArray, float | None]]] = {}
    for sid in targets:
        attack = _attack_for(network, sid)
        if attack is None:
            notes.append(f"{sid}: no reference and no measurement to attack")
            continue
        rr = ResidualRow(sid, attack.label)
        curves[sid] = {}
        for name, sim in sims.items():
            try:
                gamma = residual_dc_gain(sim, attack)[sid]
                res = sim.run(t_end, attacks=[attack])
            except Exception as exc:  # noqa: BLE001
                rr.errors[name] = _error_text(exc)
                rr.delay[name] = None
                rr.gamma[name] = None
                continue
            g = float(np.linalg.norm(gamma))
            rr.gamma[name] = g
            if not g > 0:
                rr.errors[name] = "the residual cannot see this attack (gamma = 0)"
                rr.delay[name] = None
                continue
            det = NormalizedThreshold({sid: slices[sid]}, {sid: gamma}, THRESHOLD)
            t_det = detection_times(res, det, after=attack.start)[sid]
            delay = float(t_det - attack.start) if math.isfinite(t_det) else None
            rr.delay[name] = delay
            stat = det.statistic(res.residual, DT_S)[:, 0]
            curves[sid][name] = (res.t, stat, None if delay is None else float(t_det))
        table.append(rr)
    info = {
        "rows": table,
        "designs": list(sims),
        "plotted": [d for d in ("zero", "retrofit") if d in sims],
        "t_end": t_end,
        "dt": DT_S,
        "threshold": THRESHOLD,
        "attack_start": ATTACK_START_S,
        "notes": notes,
    }
    shown = [sid for sid in curves if any(d in curves[sid] for d in ("zero", "retrofit"))]
    if not shown:
        return info, None
    cols = 2 if len(shown) > 1 else 1
    nrows = math.ceil(len(shown) / cols)
    fig = _figure(10.0 if cols == 2 else 6.0, 2.8 * nrows)
    axes = fig.subplots(nrows, cols, squeeze=False).ravel()
    colours = {"zero": "#7f7f7f", "retrofit": "#d62728"}
    for ax, sid in zip(axes, shown, strict=False):
        for name in ("zero", "retrofit"):
            if name not in curves[sid]:
                continue
            t, s, td = curves[sid][name]
            ax.plot(t, s, color=colours[name], lw=1.4, label=f"{name} observer")
            if td is not None:
                ax.axvline(td, color=colours[name], ls="-.", lw=0.9)
        ax.axhline(THRESHOLD, color="k", ls="--", lw=0.9, label=f"threshold {THRESHOLD:g}")
        ax.axvline(ATTACK_START_S, color="0.6", ls=":", lw=0.9)
        label = next(r.attack for r in table if r.subsystem == sid)
        ax.set_title(f"attack {label}", fontsize=9)
        ax.set_xlabel("time [s]")
        ax.set_ylabel("||eps_i|| / ||gamma_i||")
        ax.legend(fontsize=7, loc="lower right")
    for ax in axes[len(shown):]:
        ax.set_axis_off()
    return info, _png(fig)


def _versions() -> dict[str, str]:
    out: dict[str, str] = {}
    for name in VERSION_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return out


def _provenance(command: str | None) -> dict[str, Any]:
    try:
        version = metadata.version("retro_lmi")
    except metadata.PackageNotFoundError:  # pragma: no cover - running from a checkout
        from . import __version__ as version
    return {
        "command": command or "python API",
        "date": datetime.now(UTC).isoformat(timespec="seconds"),
        "retro_lmi": version,
        "python": platform.python_version(),
        "platform": platform.platform(),
        "versions": _versions(),
    }


# --------------------------------------------------------------------- building
def build_report(
    network: Network,
    gains: Mapping[str, ArrayLike] | None = None,
    *,
    command: str | None = None,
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

    Returns
    -------
    Report

    Raises
    ------
    FormatError, DimensionError
        ``gains`` do not fit the network. Design failures do not raise: they are
        rows of the design table.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> rep = build_report(load_example("fragile3"))
    >>> rep.assumption1.holds, rep.design("retrofit").status
    (False, 'ok')
    """
    t0 = time.perf_counter()
    if gains is not None:
        check_gains(network, gains)
    net_info = _network_section(network)
    figures: dict[str, bytes] = {"network": _network_figure(network)}
    a1 = check_assumption1(network, method="exact" if network.N <= EXACT_UP_TO else "auto")
    rows, ver = _designs_section(network, gains)
    spectra, fig_s = _spectra_section(network, rows, ver["method"])
    if fig_s is not None:
        figures["spectra"] = fig_s
    residuals, fig_r = _residuals_section(network, rows)
    if fig_r is not None:
        figures["residuals"] = fig_r
    return Report(
        title=f"retro_lmi report: {net_info['name']}",
        network=net_info, assumption1=a1, designs=rows, verification=ver,
        spectra=spectra, residuals=residuals, provenance=_provenance(command),
        figures=figures, seconds=time.perf_counter() - t0)


# -------------------------------------------------------------------- rendering
def _fmt_num(x: Any, digits: int = 6) -> str:
    if x is None:
        return "n/a"
    if isinstance(x, bool):
        return "yes" if x else "no"
    if isinstance(x, int | np.integer):
        return f"{int(x):,}"
    xf = float(x)
    if math.isnan(xf):
        return "n/a"
    if math.isinf(xf):
        return "inf" if xf > 0 else "-inf"
    return f"{xf:.{digits}g}"


def _fmt_subset(s: Any) -> str:
    if not s:
        return "none"
    return "{" + ", ".join(str(x) for x in s) + "}"


def _fmt_seconds(x: Any) -> str:
    if x is None:
        return "n/a"
    return f"{float(x):.3g} s"


def _md_cell(x: Any) -> str:
    return str(x).replace("|", "\\|").replace("\n", " ")


def _environment(fmt: Format) -> Any:
    try:
        import jinja2
    except ImportError:
        raise ImportError("reports need jinja2 (pip install 'retro_lmi[report]')") from None

    def load(name: str) -> str:
        return (resources.files("retro_lmi") / "templates" / name).read_text(encoding="utf-8")

    env = jinja2.Environment(loader=jinja2.FunctionLoader(load), autoescape=fmt == "html",
                             undefined=jinja2.StrictUndefined, trim_blocks=True,
                             lstrip_blocks=True, keep_trailing_newline=True)
    env.filters.update(num=_fmt_num, subset=_fmt_subset, seconds=_fmt_seconds, md=_md_cell)
    return env


def _context(report: Report, images: Mapping[str, str]) -> dict[str, Any]:
    a1 = report.assumption1
    return {"r": report, "a1": a1, "net": report.network, "designs": report.designs,
            "ver": report.verification, "spectra": report.spectra,
            "res": report.residuals, "prov": report.provenance, "images": images,
            "threshold": THRESHOLD, "section_ids": SECTION_IDS,
            "ill_posed_shown": a1.ill_posed_subsets[:20],
            "ill_posed_more": max(0, a1.n_ill_posed - min(20, len(a1.ill_posed_subsets)))}


def render_report(report: Report, format: Format = "html", *,
                  images: Mapping[str, str] | None = None) -> str:
    """The report as text (``html``: figures as data URIs; ``md``: figures at
    ``images[name]``, relative paths).

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> html = render_report(build_report(load_example("fragile3")))
    >>> '<section id="assumption1">' in html
    True
    """
    if format not in ("html", "md"):
        raise ValueError(f"format == {format!r}, must be 'html' or 'md'")
    if images is None:
        if format == "md":
            raise ValueError("the md format needs the image paths (use write_report)")
        images = {k: "data:image/png;base64," + base64.b64encode(v).decode("ascii")
                  for k, v in report.figures.items()}
    template = _environment(format).get_template(f"report.{format}.j2")
    return str(template.render(**_context(report, images)))


def _write_atomic(target: Path, data: bytes) -> None:
    from .io import _file_mode

    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, _file_mode(target))
        os.replace(tmp, target)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_report(report: Report, path: str | os.PathLike[str],
                 format: Format = "html") -> list[Path]:
    """Write a report, atomically (each file via a temporary file and ``os.replace``).

    Parameters
    ----------
    report : Report
    path : path-like
        The HTML or Markdown file.
    format : {"html", "md"}
        ``html``: one self-contained file. ``md``: ``path`` plus PNG figures in
        ``<stem>_files/`` next to it.

    Returns
    -------
    list of Path
        The files written (the report file first).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from retro_lmi.io import load_example
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> [p.name for p in write_report(build_report(load_example("fragile3")), d / "r.html")]
    ['r.html']
    """
    if format not in ("html", "md"):
        raise ValueError(f"format == {format!r}, must be 'html' or 'md'")
    target = Path(path)
    if target.is_dir():
        raise IsADirectoryError(f"{target}: is a directory; give a file name")
    if format == "html":
        text = render_report(report, "html")
        _write_atomic(target, text.encode("utf-8"))
        return [target]
    folder = target.with_name(f"{target.stem}_files")
    images = {k: f"{folder.name}/{k}.png" for k in report.figures}
    text = render_report(report, "md", images=images)  # render first: fail before writing
    written = []
    for k, png in report.figures.items():
        p = folder / f"{k}.png"
        _write_atomic(p, png)
        written.append(p)
    _write_atomic(target, text.encode("utf-8"))
    return [target, *written]
