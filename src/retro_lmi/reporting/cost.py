"""The cost model: predicted times of the naive and conventional designs and of the
verification over a family of sub-networks, from the measured constants of
:mod:`retro_lmi.reporting.options`; a step predicted over its budget is skipped with
:func:`over_budget`'s sentence.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .. import subsets as _subsets
from ..system import Network
from .options import (
    CONVENTIONAL_SECONDS_PER_NNZ2,
    EIG_SECONDS_PER_CUBE,
    NAIVE_SECONDS_PER_ENTRY,
    NAIVE_SECONDS_PER_LMI,
    SECONDS_PER_SUBSET,
)

__all__ = [
    "BUDGET_KNOB",
    "FIGURE_KNOB",
    "NAIVE_KNOB",
    "VERIFY_FACTOR",
    "FamilyCost",
    "family_cost",
    "over_budget",
    "predict_conventional_seconds",
    "predict_naive_seconds",
    "states",
]


#: How to raise each budget: the CLI flag and the :class:`ReportOptions` field.
BUDGET_KNOB = "--budget (ReportOptions.budget_s)"
NAIVE_KNOB = "--naive-budget (ReportOptions.naive_budget_s)"
FIGURE_KNOB = "--figure-budget (ReportOptions.figure_budget_s)"


def states(network: Network) -> list[int]:
    """The state dimension ``n_i`` of each subsystem, in network order."""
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
    ns = states(network)
    N = len(ns)
    if N > 1000:   # 2^N overflows a float: more than any budget
        return math.inf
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
    ns = states(network)
    nnz = sum(n * n for n in ns) + sum(ns[i] * ns[j] for j, i in network.graph.edges()
                                       if i != j)
    return CONVENTIONAL_SECONDS_PER_NNZ2 * float(nnz) ** 2


@dataclass
class FamilyCost:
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
VERIFY_FACTOR = {"zero": 4.0, "conventional": 6.0, "retrofit": 6.0}


def family_cost(network: Network, method: str, limit: float) -> FamilyCost:
    """Cost of ``method``'s family (``brute``: all subsets; ``exact``: the strongly
    connected ones), enumerated until the predicted time passes ``limit``.

    Parameters
    ----------
    network : Network
    method : {"brute", "exact"}
    limit : float
        Seconds; the enumeration stops (``complete`` False) once the cheapest design's
        predicted verification time exceeds it.

    Returns
    -------
    FamilyCost
    """
    ns = states(network)
    it: Any = (_subsets.all_subsets(network.N) if method == "brute" else
               _subsets.strongly_connected_subsets(network.graph))
    cost = FamilyCost(0, 0.0, True)
    for subset in it:
        d = sum(ns[k] for k in subset)
        cost.count += 1
        cost.cubes += float(d) ** 3
        if cost.count % 1024 == 0 and cost.seconds(min(VERIFY_FACTOR.values())) > limit:
            cost.complete = False
            break
    return cost


def over_budget(what: str, predicted: float, budget: float, complete: bool = True, *,
                knob: str = "the budget") -> str:
    """The reason a step is skipped: ``<what>: predicted X s > budget Y s (raise <knob>
    to run it)``.

    Parameters
    ----------
    what : str
        The step.
    predicted, budget : float
        Seconds.
    complete : bool
        False: the prediction is a lower bound (``predicted more than X s``).
    knob : str
        The budget to raise (e.g. :data:`BUDGET_KNOB`).

    Returns
    -------
    str

    Examples
    --------
    >>> over_budget("one LMI", 2.0, 1.0)
    'one LMI: predicted 2 s > budget 1 s (raise the budget to run it)'
    """
    more = "" if complete else "more than "
    return (f"{what}: predicted {more}{predicted:.3g} s > budget {budget:.3g} s "
            f"(raise {knob} to run it)")
