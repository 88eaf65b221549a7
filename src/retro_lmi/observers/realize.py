"""State-space realisations of the distributed observers on any sub-network.

Both observers take the measurements ``y_I`` and references ``r_I`` as inputs and give
``y_hat_I``, ``w_hat_I`` and the residual ``eps_I = y_I - y_hat_I`` as outputs.
With ``Phi = I - Z_I M_II``, ``Gx = Phi^{-1} W_I``, ``Gr = Phi^{-1} U_I`` and the
closed-loop blocks ``A_cl, B_cl, C_cl, D_cl`` of :class:`~retro_lmi.system.SubNetwork`:

Eq. 2 (state ``x_hat``), feedback ``H (y_hat - y)``::

    x_hat' = (A_cl + H C_cl) x_hat - H y + (B_cl + H D_cl) r
    y_hat  = C_cl x_hat + D_cl r,   w_hat = Gx x_hat + Gr r

Eq. 6, the retrofit observer (states ``x_hat``, ``chi``): ``mu = H (y_hat - y)``
drives both ``x_hat`` and ``chi``; ``nu = -W chi`` enters ``w_hat``, so
``w_hat = Gx (x_hat - chi) + Gr r`` and::

    x_hat' = A_cl (x_hat - chi) + A chi + B_cl r + mu
    chi'   = A chi + mu
    y_hat  = C_cl (x_hat - chi) + C chi + D_cl r

(``A = blkdiag A_i``, ``C = blkdiag C_i`` are the subsystems' own matrices). In the
error coordinates ``(e - chi, chi)`` with ``e = x_hat - x`` the error system is block
triangular, ``[[A_cl, 0], [H C_cl, A + H C]]``: its spectrum is
``spec A_cl(I) U spec(A_i + H_i C_i)`` (the retrofit spectrum theorem). The matrices
built here are the untransformed ones; :mod:`retro_lmi.verification` checks the theorem on
them.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..io import check_gains
from ..system import Network, block_diag

__all__ = [
    "ObserverRealization",
    "error_matrix",
    "observer",
    "retrofit_condition_markov",
    "retrofit_error_blocks",
    "stack_blocks",
]

FloatArray = NDArray[np.float64]
Kind = Literal["eq2", "retrofit"]


@dataclass(frozen=True)
class ObserverRealization:
    """An observer on ``Sigma_I`` as ``(A, B, C, D)`` with named signals.

    Inputs ``[y_I; r_I]``; outputs ``[y_hat_I; w_hat_I; eps_I]``; states ``x_hat_I``
    (eq. 2) or ``[x_hat_I; chi_I]`` (retrofit).
    """

    kind: str
    ids: tuple[str, ...]
    A: FloatArray
    B: FloatArray
    C: FloatArray
    D: FloatArray
    error_A: FloatArray
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    states: tuple[str, ...]

    def output_slice(self, name: str) -> slice:
        """Rows of ``C``/``D`` of one output group: ``"y_hat"``, ``"w_hat"``,
        ``"residual"``."""
        counts = {"y_hat": sum(1 for o in self.outputs if o.startswith("y_hat")),
                  "w_hat": sum(1 for o in self.outputs if o.startswith("w_hat")),
                  "residual": sum(1 for o in self.outputs if o.startswith("eps"))}
        order = ["y_hat", "w_hat", "residual"]
        if name not in counts:
            raise ValueError(f"output group {name!r}: use y_hat, w_hat or residual")
        start = sum(counts[k] for k in order[: order.index(name)])
        return slice(start, start + counts[name])

    def to_statespace(self) -> Any:
        """As a :class:`control.StateSpace` with the signal names."""
        import control

        return control.ss(self.A, self.B, self.C, self.D, inputs=list(self.inputs),
                          outputs=list(self.outputs), states=list(self.states),
                          name=f"{self.kind} observer on {{{','.join(self.ids)}}}")


def stack_blocks(rows_of_blocks: Sequence[Sequence[FloatArray]]) -> FloatArray:
    """A block matrix from rows of blocks, on the last two axes (so also for stacks of
    matrices with leading batch axes).

    Examples
    --------
    >>> stack_blocks([[np.eye(1), np.zeros((1, 2))], [np.ones((1, 1)), np.eye(1, 2)]])
    array([[1., 0., 0.],
           [1., 1., 0.]])
    """
    return np.concatenate([np.concatenate(list(r), axis=-1) for r in rows_of_blocks],
                          axis=-2)


def retrofit_error_blocks(A_cl: FloatArray, C_cl: FloatArray, H: FloatArray,
                          A_loc: FloatArray, C_loc: FloatArray
                          ) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
    """The four blocks of the eq. 6 (retrofit) error matrix in ``(e, chi)``.

    ``[[A_cl + H C_cl, A - A_cl + H (C - C_cl)], [H C_cl, A + H (C - C_cl)]]`` with
    ``A = blkdiag A_i`` (``A_loc``) and ``C = blkdiag C_i`` (``C_loc``); untransformed (in
    ``(e - chi, chi)`` it is ``[[A_cl, 0], [H C_cl, A + H C]]``). Works on single
    matrices and on stacks with leading batch axes.

    Parameters
    ----------
    A_cl, C_cl : ndarray
        Closed-loop blocks of the sub-network.
    H : ndarray
        Block-diagonal gain ``H_I``.
    A_loc, C_loc : ndarray
        The subsystems' own ``blkdiag A_i`` and ``blkdiag C_i``.

    Returns
    -------
    tuple of ndarray
        ``(E11, E12, E21, E22)``; :func:`stack_blocks` assembles them.

    Examples
    --------
    >>> one = np.array([[1.0]])
    >>> [float(b[0, 0]) for b in retrofit_error_blocks(-one, one, -one, -2 * one, one)]
    [-2.0, -1.0, -1.0, -2.0]
    """
    HC = H @ C_cl
    HCd = H @ (C_loc - C_cl)
    return A_cl + HC, A_loc - A_cl + HCd, HC, A_loc + HCd


def _gain_block(network: Network, members: Iterable[int],
                gains: Mapping[str, ArrayLike]) -> FloatArray:
    return block_diag([np.asarray(gains[network.ids[k]], dtype=float) for k in members])


def observer(
    network: Network,
    gains: Mapping[str, ArrayLike],
    *,
    subset: Iterable[str | int] | None = None,
    kind: Kind = "retrofit",
) -> ObserverRealization:
    """The eq. 2 or eq. 6 (retrofit) observer on ``Sigma_I`` as a state-space system.

    Parameters
    ----------
    network : Network
    gains : mapping
        ``{id: H_i}`` for every subsystem (sign convention ``H_i (y_hat_i - y_i)``).
    subset : iterable of id or position, optional
        ``I`` (default: the full network).
    kind : {"retrofit", "eq2"}

    Returns
    -------
    ObserverRealization

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.observers.designs import retrofit_design
    >>> net = radial_feeder(3)
    >>> obs = observer(net, retrofit_design(net).gains, subset=["s1", "s2"])
    >>> obs.A.shape, obs.B.shape, obs.C.shape
    ((8, 8), (8, 4), (6, 8))
    """
    if kind not in ("eq2", "retrofit"):
        raise ValueError(f"kind == {kind!r}, must be 'eq2' or 'retrofit'")
    check_gains(network, gains)
    sub = network.subnetwork(subset)
    H = _gain_block(network, sub.members, gains)
    Acl, Bcl, Ccl, Dcl = sub.A_cl, sub.B_cl, sub.C_cl, sub.D_cl
    Gx, Gr = sub.w_map
    l_, m, q = Ccl.shape[0], Bcl.shape[1], Gx.shape[0]
    inputs = tuple(sub.signal_names("l", "y") + sub.signal_names("m", "r"))
    outputs = tuple(sub.signal_names("l", "y_hat") + sub.signal_names("q", "w_hat")
                    + sub.signal_names("l", "eps"))
    Il = np.eye(l_)
    if kind == "eq2":
        A = Acl + H @ Ccl
        B = np.hstack([-H, Bcl + H @ Dcl])
        Cy = Ccl
        Cw = Gx
        states = tuple(sub.signal_names("n", "x_hat"))
        err = A
    else:
        Aloc, Cloc = sub.A, sub.C
        E11, E12, E21, E22 = retrofit_error_blocks(Acl, Ccl, H, Aloc, Cloc)
        A = stack_blocks([[E11, E12], [E21, E22]])
        B = np.block([[-H, Bcl + H @ Dcl], [-H, H @ Dcl]])
        Cy = np.hstack([Ccl, Cloc - Ccl])
        Cw = np.hstack([Gx, -Gx])
        states = tuple(sub.signal_names("n", "x_hat") + sub.signal_names("n", "chi"))
        err = A
    nx = A.shape[0]
    C = np.vstack([Cy, Cw, -Cy]) if nx else np.zeros((2 * l_ + q, 0))
    D = np.block([[np.zeros((l_, l_)), Dcl],
                  [np.zeros((q, l_)), Gr],
                  [Il, -Dcl]])
    assert B.shape == (nx, l_ + m) and D.shape == (2 * l_ + q, l_ + m)
    return ObserverRealization(kind, sub.ids, A, B, C, D, err, inputs, outputs, states)


def error_matrix(network: Network, gains: Mapping[str, ArrayLike],
                 subset: Iterable[str | int] | None = None, *,
                 kind: Kind = "retrofit") -> FloatArray:
    """State matrix of the observer's estimation-error dynamics on ``Sigma_I``.

    Eq. 2: ``A_cl(I) + H_I C_cl(I)`` (state ``e``). Retrofit: the eq. 6 error system in
    ``(e, chi)`` (untransformed; not triangular).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> net = radial_feeder(2)
    >>> zero = {k: np.zeros((2, 1)) for k in net.ids}
    >>> bool(np.allclose(error_matrix(net, zero, kind="eq2"), net.subnetwork().A_cl))
    True
    """
    return observer(network, gains, subset=subset, kind=kind).error_A


def retrofit_condition_markov(A: ArrayLike, W: ArrayLike, H: ArrayLike) -> float:
    """Largest relative Markov parameter of ``G_{omega(mu,nu)} K_i`` (zero in theory).

    ``K_i`` (eq. 5): ``chi' = A chi + H psi``, outputs ``(mu, nu) = (H psi, -W chi)``.
    ``G_{omega(mu,nu)}``: ``e' = A e + mu``, ``omega = W e + nu``. The series
    connection is built with :func:`control.series`; its transfer matrix is zero iff
    ``D`` and the Markov parameters ``C A^k B``, ``k = 0 .. n_s - 1`` (``n_s`` its
    order), vanish (Cayley–Hamilton). Returns the largest of ``||D||`` and
    ``||C A^k B|| / max(1, ||A||^k)``, relative to ``||W|| ||H||``.

    Examples
    --------
    >>> retrofit_condition_markov([[-1.0]], [[2.0]], [[3.0]])
    0.0
    """
    import control

    a = np.asarray(A, dtype=float)
    w = np.asarray(W, dtype=float)
    h = np.asarray(H, dtype=float)
    n, q, l_ = a.shape[0], w.shape[0], h.shape[1]
    if q == 0 or l_ == 0:
        return 0.0
    K = control.ss(a, h, np.vstack([np.zeros((n, n)), -w]),
                   np.vstack([h, np.zeros((q, l_))]))
    G = control.ss(a, np.hstack([np.eye(n), np.zeros((n, q))]), w,
                   np.hstack([np.zeros((q, n)), np.eye(q)]))
    S = control.series(K, G)
    As, Bs, Cs, Ds = (np.asarray(S.A), np.asarray(S.B), np.asarray(S.C), np.asarray(S.D))
    scale = float(np.linalg.norm(w, 2) * np.linalg.norm(h, 2)) or 1.0
    na = float(np.linalg.norm(As, 2))
    worst = float(np.linalg.norm(Ds, 2))
    Ak = Bs
    for k in range(As.shape[0]):
        worst = max(worst, float(np.linalg.norm(Cs @ Ak, 2)) / max(1.0, na**k))
        Ak = As @ Ak
    return worst / scale
