"""Memory: what this machine has, and what a route would take before it is built.

The routes of :func:`retro_lmi.check_assumption1` estimate the memory of an SDP or a
dense matrix before they build it and skip to the next route (with a note) when the
estimate exceeds ``max_memory`` (default :func:`default_max_memory`: half of the
machine's memory, or of the container's limit where that is smaller).

The SDP estimate (:func:`chordal_sdp_bytes`) follows what CLARABEL does with a sparse
PSD constraint: the chordal decomposition splits it into one cone per clique of a
chordal extension of its sparsity pattern, and every cone of ``k`` states holds dense
``svec(k) x svec(k)`` blocks (``svec(k) = k (k + 1) / 2``) in its KKT system and their
factors. The cliques are those of a greedy minimum-degree elimination of the pattern
at the block level (one node a subsystem, weighted by its states), stopped as soon as
the estimate passes the limit, so that a hopeless estimate costs little.
:data:`SDP_BYTES_FACTOR` was calibrated on this project's passive and random networks
(the ratio of the peak resident memory of the solve to ``8 sum svec(k)^2``).
"""

from __future__ import annotations

import heapq
import math
import os
import re
from collections.abc import Iterable, Sequence

__all__ = [
    "DENSE_BYTES_FACTOR",
    "SDP_BYTES_FACTOR",
    "SDP_BYTES_PER_NODE",
    "chordal_sdp_bytes",
    "default_max_memory",
    "format_bytes",
    "parse_memory",
    "physical_memory",
]

#: Peak memory of a CLARABEL solve per ``8 sum_k svec(k)^2`` byte of its cones (the KKT
#: blocks, their LDL factors and CLARABEL's work vectors, and cvxpy's or the sparse
#: builder's copies of the data), calibrated in ``benchmarks/bench_scale.py``.
SDP_BYTES_FACTOR = 8.0
#: Bytes per node of the pattern that a solve takes whatever its cones (the problem's
#: data and cvxpy's or the builder's bookkeeping; calibrated as above: trees of 300 and
#: 1,000 passive units take 27 and 163 MB for cones of under 1 MB).
SDP_BYTES_PER_NODE = 2e5
#: Peak memory of a dense route per byte of its dense matrices (copies, workspace).
DENSE_BYTES_FACTOR = 4.0


def physical_memory() -> float:
    """Bytes of memory this process may use: the machine's physical memory, or the
    cgroup (container) limit where that is smaller.

    Examples
    --------
    >>> physical_memory() > 2 ** 20
    True
    """
    try:
        total = float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        total = 8.0 * 2 ** 30
    for path in ("/sys/fs/cgroup/memory.max", "/sys/fs/cgroup/memory/memory.limit_in_bytes"):
        try:
            with open(path, encoding="ascii") as f:
                text = f.read().strip()
        except OSError:
            continue
        if text.isdigit() and 0 < int(text) < total:
            total = float(text)
    return total


def default_max_memory() -> float:
    """Half of :func:`physical_memory`: the default ``max_memory`` of the routes.

    Examples
    --------
    >>> default_max_memory() == physical_memory() / 2
    True
    """
    return physical_memory() / 2


_UNITS = {"": 1, "b": 1, "k": 1e3, "kb": 1e3, "m": 1e6, "mb": 1e6, "g": 1e9, "gb": 1e9,
          "t": 1e12, "tb": 1e12, "kib": 2 ** 10, "mib": 2 ** 20, "gib": 2 ** 30,
          "tib": 2 ** 40}


def parse_memory(text: str | float) -> float:
    """Bytes of a memory size such as ``"2GiB"``, ``"500MB"``, ``"1.5g"`` or ``4e9``.

    Raises
    ------
    ValueError
        Not a size > 0 (the CLI turns it into a one-line error).

    Examples
    --------
    >>> parse_memory("2GiB"), parse_memory("500 MB"), parse_memory(1e9)
    (2147483648.0, 500000000.0, 1000000000.0)
    """
    if isinstance(text, int | float) and not isinstance(text, bool):
        value = float(text)
    else:
        m = re.fullmatch(r"\s*([0-9]*\.?[0-9]+(?:[eE][+-]?[0-9]+)?)\s*([A-Za-z]*)\s*",
                         str(text))
        if m is None or m.group(2).lower() not in _UNITS:
            raise ValueError(f"{text!r} is not a memory size (use e.g. 2GiB, 500MB, 4e9)")
        value = float(m.group(1)) * _UNITS[m.group(2).lower()]
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"memory size {text!r} must be > 0")
    return value


def format_bytes(n: float) -> str:
    """A size for messages.

    Examples
    --------
    >>> format_bytes(3 * 2 ** 30), format_bytes(2048), format_bytes(float("inf"))
    ('3 GiB', '2 KiB', 'unbounded')
    """
    if not math.isfinite(n):
        return "unbounded"
    for unit, size in (("TiB", 2 ** 40), ("GiB", 2 ** 30), ("MiB", 2 ** 20), ("KiB", 2 ** 10)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{n:.0f} B"


def _svec_sq(k: float) -> float:
    s = k * (k + 1) / 2
    return s * s


def chordal_sdp_bytes(sizes: Sequence[int], edges: Iterable[tuple[int, int]], *,
                      limit: float = math.inf) -> float:
    """Estimated peak bytes of CLARABEL's chordal solve of one sparse PSD constraint.

    Parameters
    ----------
    sizes : sequence of int
        States of every node of the sparsity pattern at the block level.
    edges : iterable of (int, int)
        Pairs of nodes whose block of the constraint is not zero (either direction).
    limit : float
        Stop and return ``inf`` as soon as the estimate passes this many bytes.

    Returns
    -------
    float
        ``SDP_BYTES_FACTOR * 8 * sum_c svec(k_c)^2`` over the cliques ``c`` (of ``k_c``
        states) of a greedy minimum-degree chordal extension, plus
        ``SDP_BYTES_PER_NODE`` per node; ``inf`` when past ``limit``.

    Examples
    --------
    >>> path = chordal_sdp_bytes([2] * 100, [(i, i + 1) for i in range(99)])
    >>> cones = SDP_BYTES_FACTOR * 8 * (99 * 10 ** 2 + 3 ** 2)  # 99 bags of 4, one of 2
    >>> path == cones + 100 * SDP_BYTES_PER_NODE
    True
    >>> ring = chordal_sdp_bytes([2] * 4, [(0, 1), (1, 2), (2, 3), (3, 0)])
    >>> ring > 4 * SDP_BYTES_PER_NODE + SDP_BYTES_FACTOR * 8 * 4 * 10 ** 2  # fill-in: 6 states
    True
    >>> chordal_sdp_bytes([50] * 20, [(i, j) for i in range(20) for j in range(i)],
    ...                   limit=1e9)
    inf
    """
    n = len(sizes)
    nbr: list[set[int]] = [set() for _ in range(n)]
    for i, j in edges:
        if i != j:
            nbr[i].add(j)
            nbr[j].add(i)
    w = [float(s) for s in sizes]
    per_byte = SDP_BYTES_FACTOR * 8.0
    total = SDP_BYTES_PER_NODE * n
    alive = [True] * n
    heap = [(len(nbr[v]), v) for v in range(n)]
    heapq.heapify(heap)
    while heap:
        deg, v = heapq.heappop(heap)
        if not alive[v] or deg != len(nbr[v]):
            continue
        alive[v] = False
        bag = nbr[v]
        k = w[v] + sum(w[u] for u in bag)
        # every elimination bag is counted, also one contained in a later bag: an
        # over-estimate by at most N small terms
        total += per_byte * _svec_sq(k)
        if total > limit:
            return math.inf
        bl = list(bag)
        for a in bl:
            nbr[a].discard(v)
        for t, a in enumerate(bl):
            for b in bl[t + 1:]:
                if b not in nbr[a]:
                    nbr[a].add(b)
                    nbr[b].add(a)
        for a in bl:
            heapq.heappush(heap, (len(nbr[a]), a))
    return total
