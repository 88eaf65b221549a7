"""Report options: :class:`ReportOptions` (time budgets), the fixed sizes of each
section, the statuses a design row can have and the measured cost constants the time
bounds are predicted from (:mod:`retro_lmi.reporting.cost`).
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from typing import Literal

from ..exceptions import (
    IllPosedError,
    InvalidOptionError,
    NotDetectableError,
    SolverError,
    UndecidedError,
    VerificationError,
)

__all__ = [
    "DESIGN_FAILURES",
    "STATUS_KINDS",
    "Format",
    "ReportOptions",
]

#: A report's output format.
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
#: Distributions whose versions (:func:`importlib.metadata.version`) the provenance
#: section lists, after ``retro_lmi`` and ``python``; one that is not installed is
#: listed as ``not installed``.
VERSION_PACKAGES = ("numpy", "scipy", "cvxpy", "clarabel", "control", "networkx",
                    "python-flint", "pandapower", "matplotlib", "jinja2")
#: The gains section lists the matrices H_i of at most this many subsystems per design
#: (the first ones in network order) ...
GAINS_MAX_SUBSYSTEMS = 12
#: ... and of each matrix at most this many entries (a larger H_i is named with its
#: shape, not printed).
GAINS_MAX_ENTRIES = 64
#: The sections of every report, in order (``roc`` is added when ROC curves are given).
SECTION_IDS = ("inputs", "network", "assumption1", "designs", "gains", "spectra",
               "residuals", "provenance")
#: The status of a section (:class:`~retro_lmi.reporting.results.SectionStatus`): the
#: Assumption 1 section has the check's verdict, every other section one of these.
SECTION_STATUS_KINDS = ("complete", "partial", "skipped")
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
    margin : float
        The decay requirement (``>= 0``): stable means spectral abscissa ``< -margin``
        for the Assumption 1 check, its certificate and every design's verification.
    certificate : path-like or None
        Where the Assumption 1 section writes its certificate
        (``retro-lmi/certificate@1``, by :func:`retro_lmi.api.check`); the report then
        audits that file (:func:`retro_lmi.auditor.audit`) and shows its path, SHA-256
        and audit status. None (default): no certificate is written.

    Raises
    ------
    InvalidOptionError
        A budget that is not a finite number > 0, or a ``certificate`` that is not a
        path.

    Examples
    --------
    >>> ReportOptions(naive_budget_s=5).naive_budget_s
    5
    """

    naive_budget_s: float = 30.0
    budget_s: float = 60.0
    figure_budget_s: float = 30.0
    certificate: str | os.PathLike[str] | None = None
    margin: float = 0.0

    def __post_init__(self) -> None:
        if self.certificate is not None and (
                not isinstance(self.certificate, str | os.PathLike)
                or not os.fspath(self.certificate)):
            raise InvalidOptionError(f"certificate == {self.certificate!r}, must be a file "
                                     "path or None")
        m = self.margin
        if isinstance(m, bool) or not isinstance(m, int | float) or not (
                math.isfinite(m) and m >= 0):
            raise InvalidOptionError(f"margin == {m!r}, must be a finite number >= 0")
        for name in ("naive_budget_s", "budget_s", "figure_budget_s"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int | float) or not (
                    math.isfinite(v) and v > 0):
                raise InvalidOptionError(f"{name} == {v!r}, must be a finite number of "
                                         "seconds > 0")


