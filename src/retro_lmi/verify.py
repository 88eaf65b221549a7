"""Design verification over sub-networks: what disconnection does to each observer.

For given gains ``H_i`` the same gains are evaluated three ways on every sub-network
``Sigma_I`` (the others disconnected):

* ``zero``: ``H_i = 0``; the error matrix is the plant's ``A_cl(I)``;
* ``conventional``: the gains in eq. 2; error matrix ``A_cl(I) + H_I C_cl(I)``;
* ``retrofit``: the gains in eq. 6; the explicit (untransformed) error system in
  ``(e, chi)`` of :mod:`retro_lmi.observers.realize`, whose spectrum is checked
  against the theorem ``spec A_cl(I) U spec(A_i + H_i C_i)`` (``theorem_max_error``,
  relative, after an optimal matching of the two eigenvalue lists), and the retrofit
  condition ``G_{omega(mu,nu)} K_i = 0`` of every subsystem by its Markov parameters.

All three error matrices are block triangular over the strongly connected components
of ``G[I]`` (as ``A_cl(I)`` is), so the ``exact`` method (strongly connected
sub-networks) finds the worst abscissa over all ``2^N - 1`` subsets; ``brute`` lists
them all.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import linear_sum_assignment

from . import subsets as _subsets
from .io import check_gains
from .kernels import ClosedLoopBatch, closed_loop_batches, spectral_abscissa_batch
from .observers.realize import retrofit_condition_markov
from .parallel import map_chunks
from .resilience import DEFAULT_MARGIN, _Summary, summarise_values
from .system import WELL_POSED_RTOL, Network, block_diag

__all__ = [
    "DesignVerification",
    "VerificationReport",
    "verify_gains",
]

FloatArray = NDArray[np.float64]
#: ``auto`` enumerates all ``2^N - 1`` subsets up to this N, else the strongly
#: connected ones.
AUTO_BRUTE_UP_TO = 12


@dataclass
class DesignVerification:
    """Verification of one observer structure over the sub-networks.

    Attributes
    ----------
    design : str
        ``zero``, ``conventional`` or ``retrofit``.
    worst_abscissa : float
        Largest spectral abscissa of the error dynamics over the sub-networks checked.
    worst_subset : list of str
        Fewest-member sub-network attaining it.
    n_unstable : int
        Sub-networks (of those checked) with unstable error dynamics.
    smallest_unstable : list of str or None
    subsets_checked : int
    full_abscissa : float
        The full network alone.
    local_abscissa : dict or None
        ``retrofit``: spectral abscissa of ``A_i + H_i C_i`` per id.
    theorem_max_error : float or None
        ``retrofit``: largest relative distance between the eq. 6 error spectrum and
        ``spec A_cl(I) U spec(A_i + H_i C_i)`` over the sub-networks checked.
    retrofit_condition_max : float or None
        ``retrofit``: largest relative Markov parameter of ``G_{omega(mu,nu)} K_i``.
    """

    design: str
    worst_abscissa: float
    worst_subset: list[str]
    n_unstable: int
    smallest_unstable: list[str] | None
    subsets_checked: int
    full_abscissa: float
    local_abscissa: dict[str, float] | None = None
    theorem_max_error: float | None = None
    retrofit_condition_max: float | None = None

    @property
    def stable_everywhere(self) -> bool:
        """No checked sub-network has unstable error dynamics."""
        return self.n_unstable == 0 and self.subsets_checked > 0

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict (keys of the ``retro-lmi verify --json`` contract)."""
        d: dict[str, Any] = {
            "worst_abscissa": _num(self.worst_abscissa),
            "worst_subset": list(self.worst_subset),
            "n_unstable": self.n_unstable,
            "smallest_unstable": self.smallest_unstable,
            "subsets_checked": self.subsets_checked,
            "full_abscissa": _num(self.full_abscissa),
        }
        if self.local_abscissa is not None:
            d["local_abscissa"] = {k: _num(v) for k, v in self.local_abscissa.items()}
        if self.theorem_max_error is not None:
            d["theorem_max_error"] = _num(self.theorem_max_error)
        if self.retrofit_condition_max is not None:
            d["retrofit_condition_max"] = _num(self.retrofit_condition_max)
        return d


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass
class VerificationReport:
    """Verification of the same gains as ``zero``, ``conventional`` and ``retrofit``.

    Attributes
    ----------
    results : dict
        ``{design: DesignVerification}``.
    method : str
        ``exact`` (strongly connected sub-networks) or ``brute`` (all).
    subsets_total : int
        ``2^N - 1``.
    n_ill_posed : int
        Ill-posed sub-networks skipped.
    seconds : float
    """

    results: dict[str, DesignVerification]
    method: str
    subsets_total: int
    n_ill_posed: int
    seconds: float
    notes: list[str] = field(default_factory=list)

    def __getitem__(self, key: str) -> DesignVerification:
        return self.results[key]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready dict: one object per design, plus ``method``, ``subsets_total``,
        ``n_ill_posed``, ``seconds``."""
        d: dict[str, Any] = {k: v.to_dict() for k, v in self.results.items()}
        d.update(method=self.method, subsets_total=self.subsets_total,
                 n_ill_posed=self.n_ill_posed, seconds=self.seconds, notes=self.notes)
        return d


def _spectrum_error(got: NDArray[np.complex128], want: NDArray[np.complex128]) -> float:
    """Largest relative distance after an optimal one-to-one matching."""
    if got.size == 0:
        return 0.0
    cost = np.abs(got[:, None] - want[None, :])
    r, c = linear_sum_assignment(cost)
    return float(np.max(cost[r, c] / np.maximum(1.0, np.abs(want[c]))))


def _stack_blocks(rows_of_blocks: Sequence[Sequence[FloatArray]]) -> FloatArray:
    return np.concatenate([np.concatenate(list(r), axis=2) for r in rows_of_blocks], axis=1)


def verify_gains(
    network: Network,
    gains: Mapping[str, ArrayLike],
    *,
    designs: Iterable[str] = ("zero", "conventional", "retrofit"),
    method: Literal["auto", "exact", "brute"] = "auto",
    margin: float = DEFAULT_MARGIN,
    rtol: float = WELL_POSED_RTOL,
    max_brute: int = 22,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
) -> VerificationReport:
    """Spectral abscissa of each observer's error dynamics on every sub-network.

    Parameters
    ----------
    network : Network
    gains : mapping
        ``{id: H_i}`` (``n_i x l_i``; sign convention ``H_i (y_hat_i - y_i)``).
    designs : iterable of str
        Any of ``zero``, ``conventional``, ``retrofit``.
    method : {"auto", "exact", "brute"}
        ``auto``: ``brute`` for ``N <= 12``, else ``exact``.
    margin : float
        Stable means abscissa ``< -margin``.
    rtol : float
        Well-posedness threshold.
    max_brute : int
        ``brute`` refuses larger N.
    jobs, backend, scheduler
        Where the chunks run (see :mod:`retro_lmi.parallel`); results do not depend
        on it.

    Returns
    -------
    VerificationReport

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.observers.designs import retrofit_design
    >>> net = radial_feeder(4)
    >>> rep = verify_gains(net, retrofit_design(net).gains)
    >>> rep["retrofit"].n_unstable, rep["retrofit"].subsets_checked
    (0, 15)
    >>> bool(rep["retrofit"].theorem_max_error < 1e-8)
    True
    """
    t0 = time.perf_counter()
    check_gains(network, gains)
    wanted = list(designs)
    for d in wanted:
        if d not in ("zero", "conventional", "retrofit"):
            raise ValueError(f"design {d!r}: verify zero, conventional or retrofit")
    if method == "auto":
        method = "brute" if network.N <= AUTO_BRUTE_UP_TO else "exact"
    Hblob = {k: np.asarray(gains[k], dtype=float) for k in network.ids}
    if method == "brute":
        if network.N > max_brute:
            raise ValueError(f"brute-force verification over 2^{network.N} - 1 subsets "
                             f"refused (N > max_brute = {max_brute}); use method='exact'")
        tasks: Iterable[Any] = (
            (k, (("masks", start, start + (1 << 16)), Hblob, wanted, margin, rtol))
            for k, start in enumerate(range(1, 1 << network.N, 1 << 16)))
    elif method == "exact":
        tasks = ((k, (("subsets", c), Hblob, wanted, margin, rtol)) for k, c in
                 enumerate(_subsets.chunked(
                     _subsets.strongly_connected_subsets(network.graph), 4096)))
    else:
        raise ValueError(f"method == {method!r}, must be auto, exact or brute")

    summaries = {d: _Summary() for d in wanted}
    theorem_err = 0.0
    n_ill = 0
    for _, part in map_chunks(network, _verify_chunk, tasks, jobs=jobs, backend=backend,
                              scheduler=scheduler):
        sums, err, ill = part
        theorem_err = max(theorem_err, err)
        n_ill += ill
        for d in wanted:
            summaries[d].merge(sums[d])
    Hmats, Hfull, st, local_eigs = _prepare(network, Hblob)

    full = tuple(range(network.N))
    (fb,) = list(closed_loop_batches(network, [full], rtol=rtol, with_output=True))
    full_alpha = _batch_abscissas(fb, wanted, Hfull, st, local_eigs, network)
    ids = network.ids
    results = {}
    for d in wanted:
        s = summaries[d]
        worst = s.worst_subset
        res = DesignVerification(
            design=d, worst_abscissa=s.worst_value,
            worst_subset=[ids[k] for k in worst] if worst else [],
            n_unstable=s.n_unstable,
            smallest_unstable=[ids[k] for k in s.smallest_unstable[0]]
            if s.smallest_unstable else None,
            subsets_checked=s.checked,
            full_abscissa=float(full_alpha[d][0]) if fb.well_posed[0] else math.nan,
        )
        if d == "retrofit":
            res.local_abscissa = {k: float(np.max(v.real)) for k, v in local_eigs.items()}
            res.theorem_max_error = theorem_err
            res.retrofit_condition_max = max(
                retrofit_condition_markov(s_.A, s_.W, Hmats[s_.id])
                for s_ in network.subsystems)
        results[d] = res
    notes = []
    if n_ill:
        notes.append(f"{n_ill} ill-posed sub-networks skipped")
    return VerificationReport(results, method, _subsets.total_subsets(network.N), n_ill,
                              time.perf_counter() - t0, notes)


def _prepare(network: Network, Hmats: Mapping[str, FloatArray]) -> tuple[Any, ...]:
    Hfull = block_diag([Hmats[k] for k in network.ids])
    local_eigs = {s.id: np.asarray(np.linalg.eigvals(s.A + Hmats[s.id] @ s.C), dtype=complex)
                  for s in network.subsystems}
    return Hmats, Hfull, network.stacked, local_eigs


def _verify_chunk(network: Network, spec: tuple[Any, ...], Hmats: Mapping[str, FloatArray],
                  wanted: Sequence[str], margin: float, rtol: float
                  ) -> tuple[dict[str, _Summary], float, int]:
    """Summaries of one chunk (subsets or a bitmask range) for every design."""
    _, Hfull, st, local_eigs = _prepare(network, Hmats)
    if spec[0] == "masks":
        chunk: Any = _subsets.subset_masks_by_size(network.N, spec[1], spec[2])
    else:
        chunk = spec[1]
    sums = {d: _Summary() for d in wanted}
    err = 0.0
    ill = 0
    for b in closed_loop_batches(network, chunk, rtol=rtol, with_output=True):
        ill += int(np.count_nonzero(~b.well_posed))
        alphas = _batch_abscissas(b, wanted, Hfull, st, local_eigs, network)
        err = max(err, alphas.pop("_theorem", 0.0))
        for d in wanted:
            sums[d].merge(summarise_values(b.rows, alphas[d], b.well_posed, margin))
    return sums, err, ill


def _batch_abscissas(
    b: ClosedLoopBatch,
    wanted: Sequence[str],
    Hfull: FloatArray,
    st: Mapping[str, FloatArray],
    local_eigs: Mapping[str, NDArray[np.complex128]],
    network: Network,
) -> dict[str, Any]:
    """Abscissas of the requested error matrices for one batch (NaN where ill-posed)."""
    ok = b.well_posed
    nb = b.rows.shape[0]
    out: dict[str, Any] = {d: np.full(nb, np.nan) for d in wanted}
    if not np.any(ok):
        return out
    assert b.C_cl is not None and b.x_index is not None and b.y_index is not None
    ix, iy = b.x_index[ok], b.y_index[ok]
    Acl, Ccl = b.A_cl[ok], b.C_cl[ok]
    H = Hfull[ix[:, :, None], iy[:, None, :]]
    if "zero" in wanted:
        out["zero"][ok] = spectral_abscissa_batch(Acl)
    HC = H @ Ccl
    if "conventional" in wanted:
        out["conventional"][ok] = spectral_abscissa_batch(Acl + HC)
    if "retrofit" in wanted:
        Aloc = st["A"][ix[:, :, None], ix[:, None, :]]
        Cloc = st["C"][iy[:, :, None], ix[:, None, :]]
        HCd = H @ (Cloc - Ccl)
        E6 = _stack_blocks([[Acl + HC, Aloc - Acl + HCd], [HC, Aloc + HCd]])
        eig6 = np.linalg.eigvals(E6)
        out["retrofit"][ok] = eig6.real.max(axis=-1)
        eig_plant = np.linalg.eigvals(Acl)
        rows = b.rows[ok]
        worst = 0.0
        for r in range(rows.shape[0]):
            want = np.concatenate([eig_plant[r]] + [local_eigs[network.ids[k]]
                                                    for k in rows[r]])
            worst = max(worst, _spectrum_error(eig6[r], want))
        out["_theorem"] = worst
    return out
