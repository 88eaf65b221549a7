"""The certified margin of an enumeration: a second, tight pass over its blocks.

The float enclosures stop refining a block once it is proved stable against the
requested margin, so the largest upper enclosure says little about the decay. The
certified margin is computed in a second pass with the probe margin
``(1 - CERTIFIED_MARGIN_RTOL) |worst abscissa|`` (:func:`probe_margin`): every block is
then enclosed tightly enough to decide against it (:func:`enclosed_blocks`), and the
certified margin is ``-max upper`` (:func:`enumeration_margin`). The exact and brute
routes and the search's exact parts report it; the certificate file of
:mod:`retro_lmi.evidence` lists the enclosures of the same pass.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Sequence

from ..kernels import closed_loop_batches
from ..numerics import CERTIFIED_MARGIN_RTOL, STABLE
from ..system import Network

__all__ = ["enclosed_blocks", "enumeration_margin", "probe_margin"]

Subset = tuple[int, ...]


def enclosed_blocks(network: Network, subsets: Iterable[Sequence[int]], probe: float,
                    deadline: float = math.inf
                    ) -> list[tuple[Subset, float, float, int]] | None:
    """The abscissa enclosure of every given sub-network, computed against ``probe``.

    Parameters
    ----------
    network : Network
    subsets : iterable of position tuples
        Strongly connected subsets.
    probe : float
        The margin the enclosures are refined against (until each block is decided
        against it, or cannot be).
    deadline : float
        ``time.perf_counter()`` value; None is returned when it passes.

    Returns
    -------
    list of (subset, lower, upper, code) or None
        ``code`` is the verdict against ``probe`` (:data:`~retro_lmi.numerics.STABLE`,
        ...; ``-2``: ill-posed). None when the deadline passed.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> [(s, code) for s, _, _, code in enclosed_blocks(load_example("path6"), [(0,)], 0.0)]
    [((0,), 1)]
    """
    out: list[tuple[Subset, float, float, int]] = []
    for batch in closed_loop_batches(network, subsets):
        if time.perf_counter() > deadline:
            return None
        bd = batch.bounds(probe)
        code = bd.classify(probe)
        for r in range(batch.rows.shape[0]):
            out.append((tuple(int(x) for x in batch.rows[r]), float(bd.lower[r]),
                        float(bd.upper[r]), int(code[r]) if batch.well_posed[r] else -2))
    return out


def probe_margin(worst: float, margin: float) -> float:
    """The margin the tight pass encloses against.

    Parameters
    ----------
    worst : float
        The largest computed abscissa of the enumeration.
    margin : float
        The margin asked for.

    Returns
    -------
    float
        ``(1 - CERTIFIED_MARGIN_RTOL)`` of the worst decay, never below ``margin`` (the
        margin itself when ``worst`` is not a known negative number).

    Examples
    --------
    >>> probe_margin(-1.0, 0.0) < 1.0, probe_margin(float("nan"), 0.5)
    (True, 0.5)
    """
    if not (math.isfinite(worst) and worst < 0):
        return margin
    return max(margin, (1.0 - CERTIFIED_MARGIN_RTOL) * -worst)


def enumeration_margin(network: Network, subsets: Iterable[Sequence[int]], *,
                       worst: float, margin: float, deadline: float = math.inf
                       ) -> float | None:
    """The decay every given strongly connected sub-network provably has.

    Parameters
    ----------
    network : Network
    subsets : iterable of position tuples
        Strongly connected subsets (every one of a holding enumeration).
    worst : float
        The largest computed abscissa over them (``< -margin``).
    margin : float
        The requested margin (the enumeration proved every block below ``-margin``).
    deadline : float
        ``time.perf_counter()`` value; None is returned when it passes.

    Returns
    -------
    float or None
        ``-max upper`` of the enclosures computed against the probe
        ``max(margin, (1 - CERTIFIED_MARGIN_RTOL) |worst|)``: every sub-network has
        abscissa ``<=`` minus it. None when out of time or when a block is no longer
        decided against the probe and the enclosures prove nothing beyond ``margin``.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> from retro_lmi.subsets import strongly_connected_subsets
    >>> net = load_example("path6")
    >>> m = enumeration_margin(net, strongly_connected_subsets(net.graph),
    ...                        worst=-0.8575547109563629, margin=0.0)
    >>> 0.84 < m < 0.8575547109563629
    True
    """
    probe = probe_margin(worst, margin)
    blocks = enclosed_blocks(network, subsets, probe, deadline)
    if not blocks:
        return None
    if any(code != STABLE for _, _, _, code in blocks):
        if probe == margin:
            return None
        return enumeration_margin(network, [b[0] for b in blocks], worst=-margin,
                                  margin=margin, deadline=deadline)
    up = max(u for _, _, u, _ in blocks)
    return -up if math.isfinite(up) else None
