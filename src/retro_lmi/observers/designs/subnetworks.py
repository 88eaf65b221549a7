"""The eq. 2 error dynamics on sub-networks: their data, detectability and stability.

The error matrix of ``Sigma_I`` is block triangular over the strongly connected
components of ``G[I]``, so each diagonal block ``A_cl(C) + H_C C_cl(C)`` is evaluated
with :func:`retro_lmi.numerics.abscissa_bounds`; the PBH test runs on
``(A_cl(T), C_cl(T))`` with the eigenvalues of those blocks as candidates.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from ...exceptions import (
    IllPosedError,
    NotDetectableError,
    UndecidedError,
    UnstableDesignError,
    VerificationError,
)
from ...kernels import closed_loop_batches
from ...numerics import STABLE, UNDECIDED, UNSTABLE, growth_bounds
from ...system import Network
from ..detectability import eigen_radius, format_mode, unobservable_modes
from ..gain import FloatArray

__all__ = ["MODE_SHARE"]

#: Subsystems carrying at least this share of an unseen mode's energy are named in the
#: detectability message (a reporting choice, not a tolerance).
MODE_SHARE = 0.05


@dataclass
class _SubsetData:
    rows: NDArray[np.int64]          # (b, k) members
    A_cl: FloatArray                 # (b, n_I, n_I)
    C_cl: FloatArray                 # (b, l_I, n_I)
    scale: FloatArray                # (b,) formation scale of A_cl (kernels)


def _subset_data(network: Network, family: Iterable[Sequence[int]]) -> list[_SubsetData]:
    out = []
    for b in closed_loop_batches(network, family, with_output=True):
        if not np.all(b.well_posed):
            bad = b.rows[~b.well_posed][0]
            raise IllPosedError(f"sub-network {[network.ids[k] for k in bad]} is ill-posed "
                                "(I - Z_I M_II singular): no observer can be designed for it")
        assert b.C_cl is not None
        sc = getattr(b, "scale", None)
        scale = np.linalg.norm(b.A_cl, axis=(1, 2)) if sc is None else np.asarray(sc)
        out.append(_SubsetData(b.rows, b.A_cl, b.C_cl, scale))
    return out


def _components(network: Network, members: Sequence[int]) -> list[tuple[int, ...]]:
    """Strongly connected components of ``G[members]`` (sorted tuples)."""
    g = network.graph.subgraph(members)
    return sorted(tuple(sorted(int(x) for x in c)) for c in nx.strongly_connected_components(g))


def _fmt_ids(network: Network, members: Sequence[int]) -> str:
    return "{" + ", ".join(network.ids[k] for k in members) + "}"


def _gain_stack(network: Network, gains: dict[str, FloatArray], rows: NDArray[np.int64]
                ) -> FloatArray:
    return np.stack([_blkdiag([np.asarray(gains[network.ids[int(k)]], dtype=float)
                               for k in row]) for row in rows])


@dataclass
class _BlockBounds:
    """Abscissa enclosures of the eq. 2 error matrix ``A_cl(C) + H_C C_cl(C)`` of each
    strongly connected block ``C``."""

    blocks: list[tuple[int, ...]]
    value: FloatArray
    lower: FloatArray
    upper: FloatArray
    condition: FloatArray
    mode: list[complex]              # rightmost eigenvalue of each block

    @property
    def codes(self) -> NDArray[np.int8]:
        from ...numerics import classify

        return classify(self.lower, self.upper, 0.0)


def _error_bounds(network: Network, gains: dict[str, FloatArray] | None,
                  blocks: Sequence[tuple[int, ...]]) -> _BlockBounds:
    """Enclosures of the abscissa of every block's error matrix (``gains=None``: the
    plant's ``A_cl(C)``)."""
    out_blocks: list[tuple[int, ...]] = []
    parts: list[Any] = []
    modes: list[complex] = []
    for d in _subset_data(network, blocks):
        if gains is None:
            err, scale = d.A_cl, d.scale
        else:
            H = _gain_stack(network, gains, d.rows)
            err = d.A_cl + H @ d.C_cl
            scale = d.scale + np.linalg.norm(H, axis=(1, 2)) * np.linalg.norm(d.C_cl,
                                                                              axis=(1, 2))
        b = growth_bounds(err, scale, discrete=network.is_discrete)
        parts.append(b)
        lam = np.linalg.eigvals(err)
        modes += [complex(z[int(np.argmax(np.abs(z) if network.is_discrete else z.real))])
                  for z in lam]
        out_blocks += [tuple(int(x) for x in r) for r in d.rows]
    if not parts:
        empty = np.zeros(0)
        return _BlockBounds([], empty, empty, empty, empty, [])
    value, lower, upper, cond = (np.concatenate([getattr(b, f) for b in parts])
                                 for f in ("value", "lower", "upper", "condition"))
    return _BlockBounds(out_blocks, value, lower, upper, cond, modes)


def _verify_error_stability(network: Network, gains: dict[str, FloatArray],
                            blocks: Sequence[tuple[int, ...]], *, what: str,
                            where: Callable[[tuple[int, ...]], str],
                            certified: bool) -> dict[str, Any]:
    """Stability of the eq. 2 error dynamics on every block (margin 0).

    ``certified``: a re-checked Lyapunov LMI with decay ``>= 0`` covers every block, so
    a block the eigenvalue enclosure cannot decide is stable by that certificate (and a
    block the enclosure proves unstable contradicts it: a bug, VerificationError).
    """
    bb = _error_bounds(network, gains, blocks)
    codes = bb.codes
    bad = np.nonzero(codes == UNSTABLE)[0]
    if bad.size:
        k = int(bad[np.argmax(bb.value[bad])])
        blk = bb.blocks[k]
        msg = (f"{what}: the eq. 2 error dynamics are unstable {where(blk)}: mode lambda = "
               f"{format_mode(bb.mode[k])} (abscissa >= {bb.lower[k]:.3g})")
        if certified:
            raise VerificationError(msg + ", although the re-checked LMI certifies it "
                                    "stable: the certificate and the eigenvalue enclosure "
                                    "disagree (please report this)")
        raise UnstableDesignError(msg + f"; {bad.size} of {len(bb.blocks)} strongly "
                                  "connected blocks unstable; nothing written")
    und = np.nonzero(codes == UNDECIDED)[0]
    if und.size and not certified:
        k = int(und[np.argmax(bb.upper[und])])
        blk = bb.blocks[k]
        raise UndecidedError(
            f"{what}: stability of the eq. 2 error dynamics {where(blk)} cannot be "
            f"decided: abscissa in [{bb.lower[k]:.3g}, {bb.upper[k]:.3g}] (eigenvalue "
            f"condition {bb.condition[k]:.3g}); ask for a decay rate (decay > 0) so that "
            "the LMI certifies it, or rescale the model")
    k = int(np.argmax(bb.value)) if len(bb.blocks) else -1
    return {
        "status": "stable",
        "blocks_checked": len(bb.blocks),
        "worst_abscissa": float(bb.value[k]) if k >= 0 else None,
        "worst_abscissa_bound": float(np.max(bb.upper)) if k >= 0 else None,
        "achieved_decay": -float(np.max(bb.upper)) if k >= 0 else None,
        "worst_block": [network.ids[i] for i in bb.blocks[k]] if k >= 0 else None,
        "undecided_by_eigenvalues": int(und.size),
        "certificate": ("Lyapunov LMI (re-checked) and eigenvalue enclosure" if certified
                        else "eigenvalue enclosure (numerics.abscissa_bounds)"),
    }


def _mode_carriers(network: Network, members: Sequence[int], vec: Any) -> list[str]:
    """The members carrying at least MODE_SHARE of a mode's energy, largest first."""
    v = np.abs(np.asarray(vec)) ** 2
    off = 0
    shares = []
    for k in members:
        n = network.subsystems[k].n
        shares.append((float(v[off:off + n].sum()), network.ids[k]))
        off += n
    total = sum(x for x, _ in shares) or 1.0
    return [sid for x, sid in sorted(shares, key=lambda t: -t[0]) if x >= MODE_SHARE * total]


def _check_detectable_network(network: Network, targets: Sequence[tuple[int, ...]], *,
                              what: str) -> None:
    """PBH test of ``(A_cl(T), C_cl(T))`` for every target sub-network ``T``.

    The candidate modes are the eigenvalues of the strongly connected diagonal blocks
    of ``A_cl(T)`` not proved stable (exact: ``A_cl(T)`` is block triangular over them,
    and a block's eigenvalues are far more accurate than those of the whole matrix).
    """
    for d in _subset_data(network, targets):
        for r in range(d.rows.shape[0]):
            members = [int(x) for x in d.rows[r]]
            A, C = d.A_cl[r], d.C_cl[r]
            pos = {k: i for i, k in enumerate(members)}
            starts = np.concatenate([[0], np.cumsum([network.subsystems[k].n
                                                     for k in members])]).astype(int)
            lams: list[complex] = []
            radius = 0.0
            for comp in _components(network, members):
                idx = np.concatenate([np.arange(starts[pos[k]], starts[pos[k] + 1])
                                      for k in comp]).astype(int)
                if idx.size == 0:
                    continue
                blk = A[np.ix_(idx, idx)]
                b = growth_bounds(blk[None], discrete=network.is_discrete)
                if b.classify()[0] == STABLE:
                    continue
                lams += list(np.linalg.eigvals(blk))
                radius = max(radius, eigen_radius(b))
            if not lams:
                continue
            modes = unobservable_modes(A, C, eigenvalues=lams, radius=radius,
                                       discrete=network.is_discrete)
            name = ("the full network" if len(members) == network.N
                    else f"the sub-network {_fmt_ids(network, members)}")
            for m in modes:
                if m.unstable:
                    who = _mode_carriers(network, members, m.vector)
                    subs = ("subsystem " if len(who) == 1 else "subsystems ") + \
                        ", ".join(repr(x) for x in who)
                    raise NotDetectableError(
                        f"{what}: {name} is not detectable: the mode lambda = "
                        f"{format_mode(m.eigenvalue)} of {subs} is not stable and no "
                        "measurement "
                        "sees it (PBH test on (A_cl, C_cl)), so no observer gain makes the "
                        "error dynamics stable; nothing written")
            if modes:
                m = modes[0]
                who = _mode_carriers(network, members, m.vector)
                raise UndecidedError(
                    f"{what}: detectability of {name} cannot be decided: the mode lambda = "
                    f"{format_mode(m.eigenvalue)} of {', '.join(repr(x) for x in who)} is "
                    "not seen by any measurement and its real part is 0 to within rounding; "
                    "damp or measure that mode")


def _blkdiag(blocks: Sequence[FloatArray]) -> FloatArray:
    from ...system import block_diag

    return block_diag(list(blocks))
