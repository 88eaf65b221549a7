"""The normalisation of the paper's test: residual slices and the DC gain ``gamma_i``
from an attack to each local residual, on the joint plant + observer realisation."""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Any, Literal

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ...exceptions import BadInputError, UndecidedError
from ...numerics import STABLE, UNSTABLE, classify, growth_bounds
from ..attacks import Attack
from ..simulate import Simulator

__all__ = ["GAMMA_MODES", "GammaMode", "residual_dc_gain", "residual_slices"]

#: The normalisations of the local tests (see :func:`retro_lmi.timedomain.compare.normalisation`).
GammaMode = Literal["network", "local"]
GAMMA_MODES: tuple[GammaMode, ...] = ("network", "local")

FloatArray = NDArray[np.float64]


def residual_slices(network: Any) -> dict[str, slice]:
    """Columns of the stacked residual that belong to each subsystem."""
    off = network.offsets["l"]
    return {sid: slice(int(off[k]), int(off[k + 1])) for k, sid in enumerate(network.ids)}


def residual_dc_gain(sim: Simulator, attack: Attack,
                     connected: Iterable[str] | None = None) -> dict[str, FloatArray]:
    """DC gain from a unit attack (its channel and component) to every local residual.

    ``gamma = -C F^{-1} G + D`` of the joint plant + observer system (the realisation
    the simulator uses) on the given topology (default: all connected); in discrete
    time the gain at ``z = 1``, ``gamma = C (I - F)^{-1} G + D`` (the steady state of
    ``z[k+1] = F z[k] + G u``). The attack's
    waveform and amplitude do not enter: it is the gain per unit of the attacked
    component.

    Parameters
    ----------
    sim : Simulator
    attack : Attack
    connected : iterable of str, optional

    Returns
    -------
    dict
        ``{id: gamma_i}`` (vectors of length ``l_i``).

    Raises
    ------
    BadInputError
        The joint system is not stable (no DC gain), or its stability cannot be
        decided in floating point. Stability is evaluated block by block over the
        strongly connected blocks of the joint matrix (it is block triangular: plant,
        then observer, each over the condensation of its coupling graph), with the
        enclosures of :func:`retro_lmi.numerics.abscissa_bounds`, so that a non-normal
        cascade is not called unstable by eigenvalue errors of the whole matrix.

    Examples
    --------
    >>> from retro_lmi.system import Network, Subsystem
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> net = Network([Subsystem("a", [[-2.0]], [[0.0]], [[0.0]], [[1.0]], B=[[3.0]])])
    >>> sim = Simulator(net, design="zero")
    >>> residual_dc_gain(sim, parse_attack("a:r[0]:step:1@0"))["a"].tolist()
    [1.5]
    """
    net = sim.network
    conn = frozenset(net.ids if connected is None else connected)
    topo, lu = _dc_factor(sim, conn)
    j = _attack_input(sim, attack)
    g = topo.G[:, j]
    # continuous: F x + g = 0; discrete: x = F x + g, i.e. (F - I) x + g = 0 (the LU
    # factors are those of F - I then, see _dc_factor)
    x_ss = -sla.lu_solve(lu, g) if lu is not None else np.zeros(0)
    dc = topo.Cz["residual"] @ x_ss + topo.Du["residual"][:, j]
    return {sid: dc[sl].copy() for sid, sl in residual_slices(net).items()}


def _dc_factor(sim: Simulator, conn: frozenset[str]) -> tuple[Any, Any]:
    """The joint matrices of topology ``conn`` and the LU factors of ``F``, after the
    stability check, cached on ``sim`` (one check and one factorisation per topology:
    the isolation analysis asks for the DC gain of every subsystem's attack on every
    scenario). A failed check is cached too and raised again."""
    cache: dict[tuple[frozenset[str], frozenset[str]], Any] = \
        sim.__dict__.setdefault("_dc_factors", {})
    key = (conn, sim.observer_topology(conn))      # as the simulator's own caches
    hit = cache.get(key)
    if hit is None:
        topo = sim._topology(conn)
        F = topo.F
        hit = (topo, None)
        if F.size:
            discrete = sim.network.is_discrete
            code, _, lower, upper = joint_stability(F, discrete=discrete)
            if code != STABLE:
                what = ("is not stable" if code == UNSTABLE else
                        "cannot be shown stable in floating point")
                kind = BadInputError if code == UNSTABLE else UndecidedError
                hit = kind(
                    f"design {sim.design!r}: the joint plant + observer system {what} on "
                    f"this topology ({'spectral radius - 1' if discrete else 'spectral abscissa'}"
                    f" in [{lower:.3g}, {upper:.3g}]): the "
                    "residual has no DC gain to normalise the test (are the plant and the "
                    "gains stable?)")
            else:
                hit = (topo, sla.lu_factor(F - np.eye(F.shape[0]) if discrete else F))
        cache[key] = hit
    if isinstance(hit, Exception):
        raise hit
    return hit


def _attack_input(sim: Simulator, attack: Attack) -> int:
    """Column of the attacked component in the simulator's joint input vector."""
    m, n, q = sim.m, sim.n, sim.q
    base = {"r": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q}[attack.channel]
    return base + Simulator._attack_col(sim.network, attack)


def joint_stability(F: FloatArray, discrete: bool = False
                    ) -> tuple[int, float, float, float]:
    """Verdict code, computed growth and its enclosure ``(lower, upper)`` of ``F`` from
    its strongly connected blocks (the spectrum of a block triangular matrix is the
    union of its diagonal blocks'): the spectral abscissa, or ``rho - 1`` with
    ``discrete``."""
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import connected_components

    nc, label = connected_components(csr_matrix(F != 0), directed=True, connection="strong")
    value, lower, upper = -math.inf, -math.inf, -math.inf
    for c in range(nc):
        idx = np.flatnonzero(label == c)
        b = growth_bounds(F[np.ix_(idx, idx)][None], discrete=discrete)
        value = max(value, float(b.value[0]))
        lower, upper = max(lower, float(b.lower[0])), max(upper, float(b.upper[0]))
    code = int(classify(np.array([lower]), np.array([upper]))[0])
    return code, value, lower, upper
