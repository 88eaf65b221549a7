"""The spectra section: error-dynamics eigenvalues of each design over the strongly
connected sub-networks (which carry every eigenvalue of every sub-network), capped at
:data:`~retro_lmi.reporting.options.SPECTRA_MAX_SUBSETS` and the figure budget.
"""

from __future__ import annotations

import itertools
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from .. import subsets as _subsets
from ..kernels import closed_loop_batches
from ..observers.realize import retrofit_error_blocks, stack_blocks
from ..system import Network
from .cost import FIGURE_KNOB, states
from .options import EIG_SECONDS_PER_CUBE, SECONDS_PER_SUBSET, SPECTRA_MAX_SUBSETS
from .results import DesignRow, FloatArray

__all__ = ["error_eigs", "spectra_section"]


def _spectra_family(network: Network, n_work: float, budget: float
                    ) -> tuple[list[tuple[int, ...]], int | None, list[str]]:
    """The sub-networks whose eigenvalues are plotted: the strongly connected ones
    (their spectra are all the diagonal blocks of every sub-network), at most
    :data:`SPECTRA_MAX_SUBSETS` of them (a seeded sample), smallest first as far as
    the predicted time ``n_work * sum d^3`` fits ``budget``."""
    ns = states(network)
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
                        f"more than {25 * SPECTRA_MAX_SUBSETS:,}")
                     + f" (a map shows at most {SPECTRA_MAX_SUBSETS:,}, to stay readable); "
                       "the verification in the design table covers them all")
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
                     f"left out (predicted {spent + big:.3g} s > budget {budget:.3g} s; "
                     f"raise {FIGURE_KNOB} to plot them)")
    return kept, family_size, notes


def error_eigs(network: Network, family: Sequence[tuple[int, ...]],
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
    from ..system import block_diag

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
        if kind == "retrofit":
            Aloc = st["A"][ix[:, :, None], ix[:, None, :]]
            Cloc = st["C"][iy[:, :, None], ix[:, None, :]]
            E11, E12, E21, E22 = retrofit_error_blocks(Acl, Ccl, H, Aloc, Cloc)
            E = stack_blocks([[E11, E12], [E21, E22]])
            top, bottom = E11 - E21, E21 + E22
            zero_block = (E11 - E21) + (E12 - E22)
            scale = np.maximum(np.linalg.norm(E, ord="fro", axis=(1, 2)), 1.0)
            offdiag = max(offdiag, float(np.max(
                np.linalg.norm(zero_block, ord="fro", axis=(1, 2)) / scale)))
            out.append(np.asarray(np.linalg.eigvals(top), dtype=complex).ravel())
            out.append(np.asarray(np.linalg.eigvals(bottom), dtype=complex).ravel())
        else:
            out.append(np.asarray(np.linalg.eigvals(Acl + H @ Ccl), dtype=complex).ravel())
    eigs = np.concatenate(out) if out else np.zeros(0, dtype=complex)
    return eigs, offdiag


def spectra_section(network: Network, rows: Sequence[DesignRow], budget: float
                    ) -> tuple[dict[str, Any], bytes | None]:
    """The eigenvalues of every design with gains over the plotted sub-networks.

    Parameters
    ----------
    network : Network
    rows : sequence of DesignRow
        The design rows; those without gains get a note instead of a panel.
    budget : float
        Seconds for the eigenvalue work (the figure budget).

    Returns
    -------
    info : dict
        ``subsets_plotted``, ``subsets_family``, ``family``, ``capped``, ``cap``,
        ``n_eigenvalues``, ``rightmost``, ``retrofit_offdiagonal``, ``notes``.
    png : bytes or None
        The figure (None when there is nothing to plot).
    """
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
        eigs, off = error_eigs(network, family, row.gains, kind)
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
                    f"{_subsets.count_for_text(_subsets.total_subsets(network.N))}")
    if offdiag is not None:
        notes.append(f"retrofit: eigenvalues of the two diagonal blocks of the (e - chi, chi) "
                     f"form; its off-diagonal block is {offdiag:.1e} of the matrix norm")
    if not panels or not family:
        return info, None
    from ..plotting import figure_png, plot_error_spectra

    fig = plot_error_spectra([(row.name, e) for row, e in panels], len(family))
    return info, figure_png(fig)
