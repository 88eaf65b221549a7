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
    :func:`~retro_lmi.resilience.check_assumption1` (``exact`` for ``N <= 40``, else
    ``auto``), within :attr:`ReportOptions.budget_s`.
``designs``
    ``zero``, ``conventional`` (structured LMI), ``naive`` (all ``2^N - 1`` LMIs, only
    where its predicted time fits :attr:`ReportOptions.naive_budget_s`) and
    ``retrofit`` (Riccati, ``Q = R = 1``), or the given gains as conventional (eq. 2)
    and retrofit (eq. 6) gains; each verified over the sub-networks with
    :func:`~retro_lmi.verify.verify_gains` where the predicted time fits
    :attr:`ReportOptions.budget_s`.
``spectra``
    Error-dynamics eigenvalues of each design over the strongly connected
    sub-networks (at most :data:`SPECTRA_MAX_SUBSETS` of them, and as many as fit
    :attr:`ReportOptions.figure_budget_s`).
``residuals``
    Normalised residual of the attacked subsystem under a unit step attack on its
    first reference (or measurement), for each of the first
    :data:`RESIDUAL_MAX_SUBSYSTEMS` subsystems (as many as fit
    :attr:`ReportOptions.figure_budget_s`), with detection delays.
``provenance``
    Command line, date, package versions.

Status of a design
------------------
Every design row has exactly one status (:func:`design_status`, the one function the
table, the summary line and the JSON all use)::

    stable on all N checked sub-networks
    unstable on k of N sub-networks
    undecided on k sub-networks
    failed: <reason>
    skipped: <reason>

``N`` counts the well-posed sub-networks the verification evaluated; ill-posed ones
(no error dynamics exist there) are named after it (``...; 2 ill-posed sub-networks not
checked``). ``failed`` is only an expected answer of a synthesis (a retro_lmi exception
listed in :data:`DESIGN_FAILURES`: infeasible LMI, solver failure, undetectable or
ill-posed network, failed re-check); any other exception is a bug and propagates.

Time bounds
-----------
The report predicts the cost of each expensive step and skips it, with the predicted
time in the reason, when it exceeds its budget: the naive design from the number and
size of its LMIs (:data:`NAIVE_SECONDS_PER_LMI`, :data:`NAIVE_SECONDS_PER_ENTRY`),
the conventional design from the nonzeros of its LMI
(:data:`CONVENTIONAL_SECONDS_PER_NNZ2`), verification, spectra and residuals from the
eigenvalue work ``sum d^3`` over the sub-networks (:data:`EIG_SECONDS_PER_CUBE`,
:data:`SECONDS_PER_SUBSET`). The constants were measured on this project's reference
machine (two shared cores) and are documented where they are defined; a prediction can
be off by a factor of about 2, and solver fallbacks (a re-solve by another solver) are
not predicted. Cheap steps (the coupling-graph figure, the local retrofit gains) are not
bounded.
"""

from __future__ import annotations

import base64
import io
import itertools
import logging
import math
import os
import platform
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from importlib import metadata, resources
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from . import subsets as _subsets
from .exceptions import (
    BadInputError,
    IllPosedError,
    InvalidOptionError,
    NotDetectableError,
    SolverError,
    UndecidedError,
    VerificationError,
)
from .io import check_gains
from .kernels import closed_loop_batches
from .numerics import BLOCK_ZERO_RTOL
from .resilience import Assumption1Report, check_assumption1
from .system import Network

__all__ = [
    "DESIGN_FAILURES",
    "STATUS_KINDS",
    "DesignRow",
    "Report",
    "ReportOptions",
    "ResidualRow",
    "build_report",
    "design_status",
    "format_for_path",
    "predict_conventional_seconds",
    "predict_naive_seconds",
    "render_report",
    "write_report",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

FloatArray = NDArray[np.float64]
Format = Literal["html", "md"]

#: The exact Assumption 1 check is used up to this N (``auto`` above).
EXACT_UP_TO = 40
#: Designs are verified on all ``2^N - 1`` sub-networks up to this N (``brute``), on the
#: strongly connected ones above (``exact``: the others are block triangular over them).
BRUTE_UP_TO = 12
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
#: The status of a design row is one of these (see :func:`design_status`).
STATUS_KINDS = ("stable", "unstable", "undecided", "failed", "skipped")

#: Exceptions of a synthesis that are an answer (the row says ``failed: <reason>``):
#: infeasible or failed convex programs (:class:`SolverError`, with
#: :class:`InfeasibleError`), answers that fail the re-check (:class:`VerificationError`,
#: with :class:`UnstableDesignError`), undecidable re-checks, undetectable or ill-posed
#: networks. Every other exception is a bug and propagates.
DESIGN_FAILURES: tuple[type[Exception], ...] = (
    SolverError, VerificationError, UndecidedError, NotDetectableError, IllPosedError)

# Cost model (seconds). Naive design, measured on radial feeders N = 3..9 of orders 1
# and 2 (0.07 s .. 7.0 s including its ~10 bisection solves; fit within 20 %):
# seconds = NAIVE_SECONDS_PER_LMI * (2^N - 1) + NAIVE_SECONDS_PER_ENTRY * sum_I d_I^2,
# d_I the states of sub-network I.
#: Naive design: seconds per LMI (cvxpy compilation and solver bookkeeping).
NAIVE_SECONDS_PER_LMI = 6e-3
#: Naive design: seconds per entry ``d_I^2`` of the LMI matrices.
NAIVE_SECONDS_PER_ENTRY = 2.5e-4
#: Conventional design (one structured LMI over the full network, ~10 bisection solves):
#: seconds per squared nonzero of the closed-loop pattern (``nnz = sum_i n_i^2 +
#: sum_{j -> i} n_i n_j``). Measured on radial feeders of 10 .. 120 and complete graphs of
#: 10 and 20 order-2 subsystems (0.14 s .. 28 s, fit 7e-6 within a factor of 2); solver
#: fallbacks (CLARABEL failing, SCS re-solves) can take far longer and are not predicted.
CONVENTIONAL_SECONDS_PER_NNZ2 = 1e-5
#: Dense eigenvalue (or ``expm``, solve) work: seconds per ``d^3``. Measured 2.5e-9 ..
#: 3.3e-9 for the batched verification of radial feeders (d up to 240) and the DC gains
#: of 800 .. 1200 state joint systems.
EIG_SECONDS_PER_CUBE = 3e-9
#: Per sub-network overhead of the verification and of each spectra panel (measured
#: 4e-5 .. 5e-5 on complete graphs of 12 and 16 small subsystems).
SECONDS_PER_SUBSET = 5e-5
#: Residual DC gain (a dense solve with the joint plant + observer matrix): seconds per
#: cubed joint state (measured 2.2e-10 .. 3e-10 for 600 .. 2,400 joint states).
SOLVE_SECONDS_PER_CUBE = 3e-10
#: Simulation: seconds per step and squared joint state (a dense bound: radial feeders
#: of 100 .. 400 order-2 subsystems step at about half of it).
RUN_SECONDS_PER_STEP_STATE2 = 2.5e-10


# ----------------------------------------------------------------------- options
@dataclass(frozen=True)
class ReportOptions:
    """Time budgets of a report (seconds; each a bound on a predicted time).

    Attributes
    ----------
    naive_budget_s : float
        The naive design (``2^N - 1`` LMIs) is run only where its predicted time is at
        most this; otherwise its row says ``skipped: predicted X s > budget Y s``.
    budget_s : float
        Assumption 1 check (passed to
        :func:`~retro_lmi.resilience.check_assumption1` as ``budget``), the
        conventional design's LMI (predicted by :func:`predict_conventional_seconds`)
        and the verification of each design over the sub-networks, each.
    figure_budget_s : float
        Eigenvalue maps and residual simulations, each.

    Raises
    ------
    InvalidOptionError
        A budget that is not a finite number > 0.

    Examples
    --------
    >>> ReportOptions(naive_budget_s=5).naive_budget_s
    5
    """

    naive_budget_s: float = 30.0
    budget_s: float = 60.0
    figure_budget_s: float = 30.0

    def __post_init__(self) -> None:
        for name in ("naive_budget_s", "budget_s", "figure_budget_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and v > 0):
                raise InvalidOptionError(f"{name} == {v!r}, must be a finite number of "
                                         "seconds > 0")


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
        One of :data:`STATUS_KINDS`: ``stable``, ``unstable``, ``undecided`` (from the
        verification), ``failed`` (the synthesis raised one of
        :data:`DESIGN_FAILURES`), ``skipped`` (not run: the reason is in ``message``).
        :attr:`status_text` is the sentence every output shows.
    message : str
        The reason (``failed``, ``skipped``), else empty.
    worst_abscissa, full_abscissa : float or None
        Spectral abscissa of the error dynamics: worst over all sub-networks, and of
        the full network.
    worst_subset : list of str
    n_unstable, n_undecided, n_ill_posed, subsets_checked : int or None
        Unstable, undecided and ill-posed sub-networks among those checked.
    n_lmis, n_riccati : int or None
    seconds : float or None
        Synthesis time (None for given gains).
    predicted_seconds : float or None
        Predicted synthesis time (naive design).
    local_abscissa : float or None
        Retrofit: slowest ``A_i + H_i C_i``.
    notes : list of str
    gains : dict or None
        ``{id: H_i}`` (not rendered).
    """

    name: str
    label: str
    status: str = "skipped"
    message: str = "not evaluated"
    worst_abscissa: float | None = None
    worst_subset: list[str] = field(default_factory=list)
    full_abscissa: float | None = None
    n_unstable: int | None = None
    n_undecided: int | None = None
    n_ill_posed: int | None = None
    subsets_checked: int | None = None
    n_lmis: int | None = None
    n_riccati: int | None = None
    seconds: float | None = None
    predicted_seconds: float | None = None
    local_abscissa: float | None = None
    notes: list[str] = field(default_factory=list)
    gains: dict[str, FloatArray] | None = field(default=None, repr=False)

    @property
    def status_text(self) -> str:
        """The status sentence (:func:`design_status`)."""
        return design_status(self)

    @property
    def n_evaluated(self) -> int | None:
        """Well-posed sub-networks whose error dynamics were evaluated."""
        if self.subsets_checked is None:
            return None
        return self.subsets_checked - (self.n_ill_posed or 0)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (without the gains)."""
        return {"design": self.name, "label": self.label, "status": self.status,
                "status_text": self.status_text, "message": self.message,
                "worst_abscissa": _finite(self.worst_abscissa),
                "worst_subset": list(self.worst_subset),
                "full_abscissa": _finite(self.full_abscissa), "n_unstable": self.n_unstable,
                "n_undecided": self.n_undecided, "n_ill_posed": self.n_ill_posed,
                "subsets_checked": self.subsets_checked,
                "subsets_evaluated": self.n_evaluated, "n_lmis": self.n_lmis,
                "n_riccati": self.n_riccati, "seconds": self.seconds,
                "predicted_seconds": self.predicted_seconds,
                "local_abscissa": _finite(self.local_abscissa), "notes": list(self.notes)}


def _count(k: int, noun: str) -> str:
    return f"{k:,} {noun}" + ("" if k == 1 else "s")


def design_status(row: DesignRow) -> str:
    """The one sentence stating a design's status.

    The table, the summary line and the JSON (``status_text``) all show this sentence;
    the templates only render it.

    Parameters
    ----------
    row : DesignRow

    Returns
    -------
    str
        ``stable on all N checked sub-networks``, ``unstable on k of N sub-networks``,
        ``undecided on k sub-networks``, ``failed: <reason>`` or
        ``skipped: <reason>``; ill-posed sub-networks (``n_ill_posed``) are named after
        the first three (``; 2 ill-posed sub-networks not checked``).

    Raises
    ------
    ValueError
        ``row.status`` is not one of :data:`STATUS_KINDS`, or a verified status lacks
        its counts (a bug of the caller).

    Examples
    --------
    >>> design_status(DesignRow("zero", "H = 0", status="unstable", message="",
    ...                         n_unstable=1, n_undecided=0, n_ill_posed=0,
    ...                         subsets_checked=7))
    'unstable on 1 of 7 sub-networks'
    >>> design_status(DesignRow("naive", "", status="skipped", message="too big"))
    'skipped: too big'
    """
    kind = row.status
    if kind in ("failed", "skipped"):
        return f"{kind}: {row.message}" if row.message else kind
    if kind not in STATUS_KINDS:
        raise ValueError(f"design {row.name!r}: status {kind!r} is not one of "
                         f"{', '.join(STATUS_KINDS)}")
    evaluated = row.n_evaluated
    if evaluated is None or row.n_unstable is None:
        raise ValueError(f"design {row.name!r}: status {kind!r} without verification counts")
    if kind == "stable":
        text = ("stable on the 1 checked sub-network" if evaluated == 1 else
                f"stable on all {evaluated:,} checked sub-networks")
    elif kind == "unstable":
        text = f"unstable on {row.n_unstable:,} of {_count(evaluated, 'sub-network')}"
    else:
        text = f"undecided on {_count(row.n_undecided or 0, 'sub-network')}"
    if row.n_ill_posed:
        text += f"; {_count(row.n_ill_posed, 'ill-posed sub-network')} not checked"
    return text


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
    options : ReportOptions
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
    options: ReportOptions = field(default_factory=ReportOptions)
    figures: dict[str, bytes] = field(default_factory=dict, repr=False)
    seconds: float = 0.0

    def design(self, name: str) -> DesignRow:
        """The row of one design."""
        for row in self.designs:
            if row.name == name:
                return row
        raise KeyError(name)

    @property
    def assumption1_verdict(self) -> str:
        """``holds``, ``fails`` or ``undecided``."""
        return _a1_verdict(self.assumption1)

    def summary(self) -> str:
        """One line: Assumption 1's verdict and each design's status sentence.

        Examples
        --------
        >>> from retro_lmi.io import load_example
        >>> build_report(load_example("fragile3")).summary().split(";")[0]
        'Assumption 1 fails'
        """
        return f"Assumption 1 {self.assumption1_verdict}; " + "; ".join(
            f"{d.name}: {d.status_text}" for d in self.designs)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready summary of every section (figures omitted)."""
        res = dict(self.residuals)
        res["rows"] = [r.to_dict() for r in self.residuals["rows"]]
        return {"title": self.title, "summary": self.summary(), "network": self.network,
                "assumption1": self.assumption1.to_dict(),
                "designs": [d.to_dict() for d in self.designs],
                "verification": self.verification, "spectra": self.spectra,
                "residuals": res, "provenance": self.provenance,
                "options": {"naive_budget_s": self.options.naive_budget_s,
                            "budget_s": self.options.budget_s,
                            "figure_budget_s": self.options.figure_budget_s},
                "seconds": self.seconds}


def _a1_verdict(a1: Assumption1Report) -> str:
    return str(a1.verdict)


def _finite(x: float | None) -> float | None:
    return float(x) if x is not None and math.isfinite(x) else None


def _error_text(exc: BaseException) -> str:
    msg = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {msg[0]}" if msg else type(exc).__name__


def _stack_blocks(rows_of_blocks: Sequence[Sequence[FloatArray]]) -> FloatArray:
    """A batch of block matrices ``(b, sum rows, sum cols)`` from ``(b, r, c)`` blocks."""
    return np.concatenate([np.concatenate(list(r), axis=2) for r in rows_of_blocks], axis=1)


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


# ------------------------------------------------------------------ cost model
def _states(network: Network) -> list[int]:
    return [s.n for s in network.subsystems]


def predict_naive_seconds(network: Network) -> float:
    """Predicted time (s) of the naive design over all ``2^N - 1`` sub-networks.

    ``NAIVE_SECONDS_PER_LMI * (2^N - 1) + NAIVE_SECONDS_PER_ENTRY * sum_I d_I^2`` with
    ``d_I`` the states of ``I``; ``sum_I d_I^2 = 2^(N-2) (sum n_i^2 + (sum n_i)^2)``
    (each state pair shares ``2^(N-1)`` or ``2^(N-2)`` subsets).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> round(predict_naive_seconds(radial_feeder(3)), 3)  # 7 LMIs, sum d^2 = 96
    0.066
    """
    ns = _states(network)
    N = len(ns)
    squares = (sum(n * n for n in ns) + sum(ns) ** 2) * 2.0 ** (N - 2)
    return NAIVE_SECONDS_PER_LMI * float(_subsets.total_subsets(N)) + \
        NAIVE_SECONDS_PER_ENTRY * squares


def predict_conventional_seconds(network: Network) -> float:
    """Predicted time (s) of the structured conventional LMI over the full network:
    ``CONVENTIONAL_SECONDS_PER_NNZ2 * nnz^2`` with ``nnz`` the nonzeros of the
    closed-loop pattern (diagonal blocks and coupling edges).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> round(predict_conventional_seconds(radial_feeder(3)), 4)  # nnz = 3*4 + 4*4 = 28
    0.0078
    """
    ns = _states(network)
    nnz = sum(n * n for n in ns) + sum(ns[i] * ns[j] for j, i in network.graph.edges()
                                       if i != j)
    return CONVENTIONAL_SECONDS_PER_NNZ2 * float(nnz) ** 2


@dataclass
class _FamilyCost:
    """Sub-networks of a verification family and their eigenvalue work ``sum d^3``
    (``complete`` False: the enumeration stopped at ``limit``, the sums are lower bounds)."""

    count: int
    cubes: float
    complete: bool

    def seconds(self, factor: float) -> float:
        """Predicted time with ``factor * EIG_SECONDS_PER_CUBE * d^3`` work per
        sub-network."""
        return SECONDS_PER_SUBSET * self.count + EIG_SECONDS_PER_CUBE * factor * self.cubes


#: Verification work per design, in units of ``EIG_SECONDS_PER_CUBE * d^3``: the
#: abscissa enclosures (eigenvectors, their condition, Bauer-Fike radii) cost several
#: eigenvalue computations, the eq. 6 check adds the local blocks and the
#: ``(e - chi, chi)`` form. Measured on radial feeders of 30 .. 90 order-2 subsystems
#: (465 .. 4,095 sub-networks, 0.13 s .. 42 s, two shared cores): 1.4 .. 5.5 (zero),
#: 2.9 .. 11 (conventional), 1.4 .. 7 (retrofit); the factors are near the middle, so
#: a prediction can be off by a factor of 2 either way under load.
_VERIFY_FACTOR = {"zero": 4.0, "conventional": 6.0, "retrofit": 6.0}


def _family_cost(network: Network, method: str, limit: float) -> _FamilyCost:
    """Cost of ``method``'s family (``brute``: all subsets; ``exact``: the strongly
    connected ones), enumerated until the predicted time passes ``limit``."""
    ns = _states(network)
    it: Any = (_subsets.all_subsets(network.N) if method == "brute" else
               _subsets.strongly_connected_subsets(network.graph))
    cost = _FamilyCost(0, 0.0, True)
    for subset in it:
        d = sum(ns[k] for k in subset)
        cost.count += 1
        cost.cubes += float(d) ** 3
        if cost.count % 1024 == 0 and cost.seconds(min(_VERIFY_FACTOR.values())) > limit:
            cost.complete = False
            break
    return cost


def _over_budget(what: str, predicted: float, budget: float, complete: bool = True) -> str:
    more = "" if complete else "more than "
    return (f"{what}: predicted {more}{predicted:.3g} s > budget {budget:.3g} s "
            "(raise the budget to run it)")


# ------------------------------------------------------------------- designs
def _row_from_verification(row: DesignRow, ver: Any, key: str) -> None:
    r = ver[key]
    row.worst_abscissa = r.worst_abscissa
    row.worst_subset = list(r.worst_subset)
    row.full_abscissa = r.full_abscissa
    row.n_unstable = r.n_unstable
    row.n_undecided = r.n_undecided
    row.n_ill_posed = ver.n_ill_posed
    row.subsets_checked = r.subsets_checked
    if row.n_evaluated is not None and row.n_evaluated <= 0:
        row.status = "skipped"
        row.message = (f"no well-posed sub-network to evaluate "
                       f"({_count(ver.n_ill_posed, 'ill-posed sub-network')})")
    else:
        row.status, row.message = r.status, ""
    if key == "retrofit" and r.local_abscissa:
        row.local_abscissa = max(r.local_abscissa.values())
        if r.theorem_max_error is not None:
            row.notes.append(f"retrofit spectrum theorem: largest relative mismatch "
                             f"{r.theorem_max_error:.1e}")
        for what, err in (("the (e - chi, chi) form", r.theorem_max_error),
                          ("the retrofit condition G K_i = 0", r.retrofit_condition_max)):
            if err is not None and not err <= BLOCK_ZERO_RTOL:
                row.notes.append(f"CHECK FAILS: {what} deviates by {err:.1e} > "
                                 f"{BLOCK_ZERO_RTOL:.0e} (relative); retro-lmi verify "
                                 "fails on these gains")
    if r.n_undecided and r.undecided_subset:
        row.notes.append(f"undecided on {_count(r.n_undecided, 'sub-network')}, e.g. "
                         + _fmt_subset(r.undecided_subset))
    if r.n_unstable and r.smallest_unstable:
        row.notes.append("smallest unstable sub-network " + _fmt_subset(r.smallest_unstable))


def _verify_row(network: Network, row: DesignRow, key: str, method: str,
                cost: _FamilyCost, budget: float) -> Any:
    """Verify ``row.gains`` as ``key`` (zero / conventional (eq. 2) / retrofit), or mark
    the row skipped when the predicted time exceeds ``budget``."""
    from .verify import verify_gains

    assert row.gains is not None
    predicted = cost.seconds(_VERIFY_FACTOR[key])
    if not cost.complete or predicted > budget:
        row.status = "skipped"
        row.message = _over_budget(f"verification over {cost.count:,}"
                                   + ("" if cost.complete else "+") + " sub-networks",
                                   predicted, budget, cost.complete)
        return None
    ver = verify_gains(network, row.gains, designs=(key,), method=method)  # type: ignore[arg-type]
    _row_from_verification(row, ver, key)
    return ver


def _synthesise(row: DesignRow, make: Callable[[], Any]) -> None:
    """Run a design; an expected failure (:data:`DESIGN_FAILURES`) becomes the row's
    ``failed: <reason>``, anything else propagates."""
    t0 = time.perf_counter()
    try:
        d = make()
    except DESIGN_FAILURES as exc:
        row.status, row.message = "failed", _error_text(exc)
        row.seconds = time.perf_counter() - t0
        return
    row.gains = d.gains
    row.seconds = d.seconds
    row.n_lmis, row.n_riccati = d.n_lmis, d.n_riccati
    row.notes.extend(d.notes)


def _designs_section(network: Network, gains: Mapping[str, ArrayLike] | None,
                     options: ReportOptions) -> tuple[list[DesignRow], dict[str, Any]]:
    from .observers.designs import (
        conventional_design,
        naive_design,
        retrofit_design,
        zero_design,
    )

    N = network.N
    rows: list[DesignRow] = []
    given = None if gains is None else {k: np.asarray(v, dtype=float) for k, v in gains.items()}

    zero = DesignRow("zero", "H_i = 0 (no error feedback)")
    _synthesise(zero, lambda: zero_design(network))
    rows.append(zero)

    if given is None:
        conv = DesignRow("conventional", "structured LMI on the full network, eq. 2",
                         predicted_seconds=predict_conventional_seconds(network))
        assert conv.predicted_seconds is not None
        if conv.predicted_seconds <= options.budget_s:
            _synthesise(conv, lambda: conventional_design(network, method="structured"))
        else:
            conv.message = _over_budget(f"one LMI of {network.dims['n']:,} states",
                                        conv.predicted_seconds, options.budget_s)
    else:
        conv = DesignRow("conventional", "given gains in eq. 2", gains=given, n_lmis=0,
                         n_riccati=0, notes=["gains read from the gains file"])
    rows.append(conv)

    total = _subsets.total_subsets(N)
    naive = DesignRow("naive", "one LMI per sub-network, eq. 2", n_lmis=total)
    naive.predicted_seconds = predict_naive_seconds(network)
    if naive.predicted_seconds <= options.naive_budget_s:
        _synthesise(naive, lambda: naive_design(network, subsets="all", max_subsystems=N))
    else:
        count = f"{total:,}" if total < 10 ** 9 else f"{float(total):.3g}"
        naive.message = _over_budget(f"2^N - 1 = {count} LMIs", naive.predicted_seconds,
                                     options.naive_budget_s)
    rows.append(naive)

    if given is None:
        retro = DesignRow("retrofit", "local Riccati gains (Q = R = 1), eq. 6")
        _synthesise(retro, lambda: retrofit_design(network, method="riccati", Q=1.0, R=1.0))
    else:
        retro = DesignRow("retrofit", "given gains in eq. 6", gains=given, n_lmis=0,
                          n_riccati=0, notes=["gains read from the gains file"])
    rows.append(retro)

    method = "brute" if N <= BRUTE_UP_TO else "exact"
    cost = _family_cost(network, method, options.budget_s)
    notes: list[str] = []
    ill_posed: list[list[str]] = []
    for row in rows:
        if row.gains is None:
            continue
        key = {"zero": "zero", "conventional": "conventional", "naive": "conventional",
               "retrofit": "retrofit"}[row.name]
        ver = _verify_row(network, row, key, method, cost, options.budget_s)
        if ver is not None:
            notes = list(ver.notes)
            ill_posed = [list(s) for s in ver.ill_posed_subsets]
    for row in rows:
        if row.status not in STATUS_KINDS:  # pragma: no cover - a bug of this module
            raise AssertionError(f"design {row.name}: status {row.status!r}")
    info = {
        "method": method,
        "subsets_total": total,
        "subsets_in_family": cost.count if cost.complete else None,
        "family": ("all sub-networks" if method == "brute" else
                   "strongly connected sub-networks (worst abscissa is over all subsets; "
                   "unstable counts are among those checked)"),
        "ill_posed_subsets": ill_posed,
        "notes": notes,
    }
    return rows, info


# ------------------------------------------------------------------- spectra
def _spectra_family(network: Network, n_work: float, budget: float
                    ) -> tuple[list[tuple[int, ...]], int | None, list[str]]:
    """The sub-networks whose eigenvalues are plotted: the strongly connected ones
    (their spectra are all the diagonal blocks of every sub-network), at most
    :data:`SPECTRA_MAX_SUBSETS` of them (a seeded sample), smallest first as far as
    the predicted time ``n_work * sum d^3`` fits ``budget``."""
    ns = _states(network)
    it = _subsets.strongly_connected_subsets(network.graph)
    pool = list(itertools.islice(it, 25 * SPECTRA_MAX_SUBSETS))
    family_size = len(pool) if len(pool) < 25 * SPECTRA_MAX_SUBSETS else None
    notes: list[str] = []
    if len(pool) > SPECTRA_MAX_SUBSETS:
        rng = np.random.default_rng(0)
        pick = rng.choice(len(pool), size=SPECTRA_MAX_SUBSETS, replace=False)
        chosen = [pool[k] for k in pick]
        notes.append(f"capped: {len(chosen):,} sub-networks plotted (a seeded sample) of "
                     + (f"{family_size:,}" if family_size is not None else
                        f"more than {25 * SPECTRA_MAX_SUBSETS:,}"))
    else:
        chosen = pool
    chosen.sort(key=lambda s: (sum(ns[k] for k in s), s))
    spent, kept = 0.0, []
    for s in chosen:
        d = float(sum(ns[k] for k in s))
        step = (SECONDS_PER_SUBSET + EIG_SECONDS_PER_CUBE * d ** 3) * n_work
        if spent + step > budget:
            break
        spent += step
        kept.append(s)
    if len(kept) < len(chosen):
        rest = chosen[len(kept):]
        big = sum((SECONDS_PER_SUBSET + EIG_SECONDS_PER_CUBE
                   * float(sum(ns[k] for k in s)) ** 3) * n_work for s in rest)
        notes.append(f"time bound: the {len(rest):,} largest of {len(chosen):,} sub-networks "
                     f"left out (predicted {spent + big:.3g} s > budget {budget:.3g} s)")
    return kept, family_size, notes


def _error_eigs(network: Network, family: Sequence[tuple[int, ...]],
                gains: Mapping[str, FloatArray], kind: str
                ) -> tuple[NDArray[np.complex128], float]:
    """All error-dynamics eigenvalues over ``family`` (``kind`` eq2 or retrofit) and,
    for retrofit, the largest relative size of the block that must vanish.

    The eq. 6 error matrix ``E`` in ``(e, chi)`` is taken to ``(e - chi, chi)`` by the
    exact similarity ``T E T^-1``, ``T = [[I, -I], [0, I]]``, which is block
    triangular: ``[[E11 - E21, *], [E21, E21 + E22]]`` with ``* = 0`` in exact
    arithmetic. Its spectrum is that of the two diagonal blocks (``A_cl(I)`` and
    ``blkdiag(A_i + H_i C_i)``), computed block by block instead of from the whole
    non-normal matrix.
    """
    from .system import block_diag

    Hfull = block_diag([np.asarray(gains[k], dtype=float) for k in network.ids])
    st = network.stacked
    out: list[NDArray[np.complex128]] = []
    offdiag = 0.0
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
            d = Acl.shape[-1]
            E11, E12, E21, E22 = (E[:, :d, :d], E[:, :d, d:], E[:, d:, :d], E[:, d:, d:])
            top, bottom = E11 - E21, E21 + E22
            zero_block = (E11 - E21) + (E12 - E22)
            scale = np.maximum(np.linalg.norm(E, ord="fro", axis=(1, 2)), 1.0)
            offdiag = max(offdiag, float(np.max(
                np.linalg.norm(zero_block, ord="fro", axis=(1, 2)) / scale)))
            out.append(np.asarray(np.linalg.eigvals(top), dtype=complex).ravel())
            out.append(np.asarray(np.linalg.eigvals(bottom), dtype=complex).ravel())
        else:
            out.append(np.asarray(np.linalg.eigvals(Acl + HC), dtype=complex).ravel())
    eigs = np.concatenate(out) if out else np.zeros(0, dtype=complex)
    return eigs, offdiag


def _spectra_section(network: Network, rows: Sequence[DesignRow], budget: float
                     ) -> tuple[dict[str, Any], bytes | None]:
    usable = [row for row in rows if row.gains is not None]
    # per sub-network: the closed loop (d^3), eq. 2 eigenvalues (d^3) per eq. 2 design,
    # the two diagonal blocks of the eq. 6 form (2 d^3)
    n_work = 1.0 + sum(2.0 if r.name == "retrofit" else 1.0 for r in usable)
    family, family_size, notes = _spectra_family(network, n_work, budget)
    panels = []
    offdiag: float | None = None
    for row in rows:
        if row.gains is None:
            notes.append(f"{row.name}: no gains ({row.status_text}), no panel")
            continue
        kind = "retrofit" if row.name == "retrofit" else "eq2"
        eigs, off = _error_eigs(network, family, row.gains, kind)
        if kind == "retrofit":
            offdiag = off
        panels.append((row, eigs))
    info = {
        "subsets_plotted": len(family),
        "subsets_family": family_size,
        "family": "strongly connected sub-networks",
        "capped": any(n.startswith(("capped", "time bound")) for n in notes),
        "cap": SPECTRA_MAX_SUBSETS,
        "n_eigenvalues": {row.name: int(e.size) for row, e in panels},
        "rightmost": {row.name: (float(e.real.max()) if e.size else None)
                      for row, e in panels},
        "retrofit_offdiagonal": offdiag,
        "notes": notes,
    }
    notes.insert(0, "every sub-network's error matrix is block triangular over its strongly "
                    "connected pieces, so these sub-networks carry every eigenvalue of all "
                    f"{_subsets.total_subsets(network.N):,}")
    if offdiag is not None:
        notes.append(f"retrofit: eigenvalues of the two diagonal blocks of the (e - chi, chi) "
                     f"form; its off-diagonal block is {offdiag:.1e} of the matrix norm")
    if not panels or not family:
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


def _horizon(rows: Sequence[DesignRow]) -> tuple[float, str | None]:
    """Attack start plus about six time constants of the slowest full-network mode (the
    zero design's verified full-network abscissa), and a note when it is unknown."""
    alpha = next((r.full_abscissa for r in rows if r.name == "zero"), None)
    if alpha is not None and math.isfinite(alpha) and alpha < 0:
        return ATTACK_START_S + float(np.clip(6.0 / -alpha, 5.0, 40.0)), None
    return ATTACK_START_S + 10.0, ("horizon 10 s after the attack: the full network is "
                                   "unstable, or its stability was not verified")


def _residuals_section(network: Network, rows: Sequence[DesignRow], budget: float
                       ) -> tuple[dict[str, Any], bytes | None]:
    from .detect import NormalizedThreshold, detection_times, residual_dc_gain, residual_slices
    from .simulate import Simulator

    t_end, horizon_note = _horizon(rows)
    slices = residual_slices(network)
    notes: list[str] = [horizon_note] if horizon_note else []
    plant = next((r.full_abscissa for r in rows if r.name == "zero"), None)
    n_states = network.dims["n"]
    steps = round(t_end / DT_S) + 1
    sims: dict[str, Any] = {}
    no_gain: dict[str, str] = {}
    per_attack = 0.0
    for r in rows:
        if r.gains is None:
            continue
        full = r.full_abscissa
        sims[r.name] = Simulator(network, r.gains, design=r.name, dt=DT_S)
        # verified unstable: no DC gain; unknown (not verified: None, ill-posed: NaN):
        # residual_dc_gain decides, block by block
        if plant is not None and full is not None and (plant >= 0 or full >= 0):
            which = "plant is" if plant >= 0 else "error dynamics are"
            no_gain[r.name] = (f"no DC gain: the full network's {which} unstable "
                               f"(abscissa {max(plant, full):.4g})")
            continue
        nz = n_states * (3 if r.name == "retrofit" else 2)
        # the DC gain (a solve; its stability test is block by block) and the steps
        per_attack += SOLVE_SECONDS_PER_CUBE * nz ** 3 + \
            RUN_SECONDS_PER_STEP_STATE2 * steps * nz ** 2
    candidates = [sid for sid in network.ids if _attack_for(network, sid) is not None]
    for sid in network.ids:
        if sid not in candidates:
            notes.append(f"{sid}: no reference and no measurement to attack")
    if not sims:
        candidates = []
    n_fit = len(candidates) if per_attack <= 0 else int(budget // per_attack)
    n_targets = min(RESIDUAL_MAX_SUBSYSTEMS, len(candidates), n_fit)
    targets = candidates[:n_targets]
    if n_targets < min(RESIDUAL_MAX_SUBSYSTEMS, len(candidates)):
        notes.append(_over_budget(
            f"time bound: attacks on {n_targets} of {len(candidates)} subsystems; one attack "
            f"on every design", per_attack, budget))
    elif len(candidates) > n_targets:
        notes.append(f"attacks on the first {n_targets} of {len(candidates)} subsystems only")
    table: list[ResidualRow] = []
    curves: dict[str, dict[str, tuple[FloatArray, FloatArray, float | None]]] = {}
    for sid in targets:
        attack = _attack_for(network, sid)
        rr = ResidualRow(sid, attack.label)
        curves[sid] = {}
        for name, sim in sims.items():
            if name in no_gain:
                rr.errors[name], rr.delay[name], rr.gamma[name] = no_gain[name], None, None
                continue
            try:
                gamma = residual_dc_gain(sim, attack)[sid]
            except BadInputError as exc:  # its answer "no DC gain" (unstable or undecided)
                rr.errors[name], rr.delay[name], rr.gamma[name] = _error_text(exc), None, None
                continue
            res = sim.run(t_end, attacks=[attack])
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
        "predicted_seconds_per_attack": per_attack,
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
    options: ReportOptions | None = None,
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
        Time budgets (default :class:`ReportOptions()`).

    Returns
    -------
    Report

    Raises
    ------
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
    net_info = _network_section(network)
    figures: dict[str, bytes] = {"network": _network_figure(network)}
    a1 = check_assumption1(network, method="exact" if network.N <= EXACT_UP_TO else "auto",
                           budget=opts.budget_s)
    rows, ver = _designs_section(network, gains, opts)
    spectra, fig_s = _spectra_section(network, rows, opts.figure_budget_s)
    if fig_s is not None:
        figures["spectra"] = fig_s
    residuals, fig_r = _residuals_section(network, rows, opts.figure_budget_s)
    if fig_r is not None:
        figures["residuals"] = fig_r
    return Report(
        title=f"retro_lmi report: {net_info['name']}",
        network=net_info, assumption1=a1, designs=rows, verification=ver,
        spectra=spectra, residuals=residuals, provenance=_provenance(command),
        options=opts, figures=figures, seconds=time.perf_counter() - t0)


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
    return {"r": report, "a1": a1, "a1_verdict": report.assumption1_verdict,
            "net": report.network, "designs": report.designs,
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
        raise InvalidOptionError(f"format == {format!r}, must be 'html' or 'md'")
    if images is None:
        if format == "md":
            raise InvalidOptionError("the md format needs the image paths (use write_report)")
        images = {k: "data:image/png;base64," + base64.b64encode(v).decode("ascii")
                  for k, v in report.figures.items()}
    template = _environment(format).get_template(f"report.{format}.j2")
    return str(template.render(**_context(report, images)))


#: Output file suffixes of each format.
SUFFIXES: dict[str, Format] = {".html": "html", ".htm": "html", ".md": "md",
                               ".markdown": "md"}


def format_for_path(path: str | os.PathLike[str], format: str | None = None, *,
                    path_name: str = "path", format_name: str = "format") -> Format:
    """The format of a report file: from its suffix, which must agree with ``format``.

    Parameters
    ----------
    path : path-like
    format : {"html", "md"}, optional
    path_name, format_name : str
        How the messages name the two (e.g. ``-o`` and ``--format`` on the CLI).

    Returns
    -------
    {"html", "md"}

    Raises
    ------
    InvalidOptionError
        An unknown format or suffix, or a suffix that disagrees with ``format``.

    Examples
    --------
    >>> format_for_path("r.md")
    'md'
    >>> format_for_path("r.md", "html")  # doctest: +ELLIPSIS
    Traceback (most recent call last):
    ...
    retro_lmi.exceptions.InvalidOptionError: path r.md is a Markdown file name but ...
    """
    if format is not None and format not in ("html", "md"):
        raise InvalidOptionError(f"{format_name} {format!r}: use html or md")
    suffix = Path(path).suffix.lower()
    if suffix not in SUFFIXES:
        what = f"suffix {suffix!r}" if suffix else "no suffix"
        raise InvalidOptionError(f"{path_name} {os.fspath(path)}: {what}; a report is .html "
                                 "(or .htm) or .md (or .markdown)")
    found = SUFFIXES[suffix]
    if format is not None and format != found:
        kind = {"html": "an HTML", "md": "a Markdown"}[found]
        want = {"html": ".html", "md": ".md"}[format]
        raise InvalidOptionError(f"{path_name} {os.fspath(path)} is {kind} file name but "
                                 f"{format_name} is {format}: give a {want} file or "
                                 f"{format_name} {found}")
    return found


def _os_error(exc: OSError, target: Path) -> OSError:
    """The same kind of error (``PermissionError``, ...) with a message naming the
    user's path instead of a temporary file."""
    msg = f"cannot write {target}: {exc.strerror or exc or type(exc).__name__}"
    return type(exc)(exc.errno, msg) if exc.errno is not None else type(exc)(msg)


def _write_atomic(target: Path, data: bytes) -> None:
    """Write ``data`` to ``target`` with :func:`retro_lmi.io.write_atomic` (the folder
    must exist; errors name ``target``; an existing file is left unchanged)."""
    from .io import write_atomic

    write_atomic(target, lambda tmp: Path(tmp).write_bytes(data))


def write_report(report: Report, path: str | os.PathLike[str],
                 format: Format | None = None) -> list[Path]:
    """Write a report, atomically (each file via a temporary file and ``os.replace``).

    Parameters
    ----------
    report : Report
    path : path-like
        The HTML (``.html``, ``.htm``) or Markdown (``.md``, ``.markdown``) file; its
        folder must exist.
    format : {"html", "md"}, optional
        ``html``: one self-contained file. ``md``: ``path`` plus PNG figures in
        ``<stem>_files/`` next to it. Default: from the suffix, which must agree.

    Returns
    -------
    list of Path
        The files written (the report file first).

    Raises
    ------
    InvalidOptionError
        Unknown format or suffix, or the two disagree (:func:`format_for_path`).
    OSError
        The folder does not exist (folders are never created, except ``<stem>_files/``),
        ``path`` is a folder, or writing fails (the message names ``path``, never a
        temporary file).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from retro_lmi.io import load_example
    >>> d = pathlib.Path(tempfile.mkdtemp())
    >>> [p.name for p in write_report(build_report(load_example("fragile3")), d / "r.html")]
    ['r.html']
    """
    from .io import check_output_path

    target = Path(path)
    fmt = format_for_path(target, format)
    check_output_path(target)
    if fmt == "html":
        text = render_report(report, "html")
        _write_atomic(target, text.encode("utf-8"))
        return [target]
    folder = target.with_name(f"{target.stem}_files")
    images = {k: f"{folder.name}/{k}.png" for k in report.figures}
    text = render_report(report, "md", images=images)  # render first: fail before writing
    written = []
    if report.figures:
        try:
            folder.mkdir(exist_ok=True)  # the figures' own folder, next to the report
        except OSError as exc:
            raise _os_error(exc, folder) from None
    for k, png in report.figures.items():
        p = folder / f"{k}.png"
        _write_atomic(p, png)
        written.append(p)
    _write_atomic(target, text.encode("utf-8"))
    return [target, *written]
