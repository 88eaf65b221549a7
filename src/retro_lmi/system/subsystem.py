"""One subsystem ``Sigma_i`` of eq. 1: its nine matrices, validated at construction."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..exceptions import BadInputError, DimensionError
from .matrices import _OPTIONAL, _REQUIRED, MATRIX_NAMES, FloatArray, _as_matrix, _check_shape
from .transfer import check_time_base, statespace_matrices, time_base_of

__all__ = ["Subsystem"]


@dataclass(frozen=True, eq=False, init=False)
class Subsystem:
    """One subsystem ``Sigma_i`` of eq. 1.

    Parameters
    ----------
    id : str
        Unique, non-empty name of the subsystem.
    A, L, W, C : array_like
        ``A`` is ``n x n``, ``L`` is ``n x p``, ``W`` is ``q x n``, ``C`` is ``l x n``.
        ``p`` (interconnection inputs), ``q`` (interconnection outputs) and ``l``
        (measurements) are read from ``L``, ``W`` and ``C``; any of them may be 0.
    B, Z, U, E, D : array_like, optional
        ``B`` ``n x m``, ``Z`` ``q x p``, ``U`` ``q x m``, ``E`` ``l x p``, ``D`` ``l x m``.
        Absent blocks are zeros. ``m`` (references) is read from the first of ``B``,
        ``U``, ``D`` that is given, or from ``m``.
    m : int, optional
        Number of reference inputs when none of ``B``, ``U``, ``D`` is given
        (default 0).
    dt : float, optional
        The time base, as python-control says it: ``None`` unspecified (the network's;
        default), ``0`` continuous time, ``T > 0`` discrete time with sampling period
        ``T`` (``x[k+1] = A x[k] + L v[k] + B r[k]``).

    Raises
    ------
    DimensionError
        A matrix has the wrong shape; the message names the subsystem, the matrix,
        the expected and the found shape.
    ValueError
        Non-numeric or non-finite entries, or an empty id.

    Examples
    --------
    >>> s = Subsystem("s1", A=[[-1.0]], L=[[1.0]], W=[[1.0]], C=[[1.0]])
    >>> s.n, s.p, s.q, s.l, s.m
    (1, 1, 1, 1, 0)
    """

    id: str
    A: FloatArray
    L: FloatArray
    W: FloatArray
    C: FloatArray
    B: FloatArray
    Z: FloatArray
    U: FloatArray
    E: FloatArray
    D: FloatArray
    m: int
    dt: float | None

    def __init__(
        self,
        id: str,  # noqa: A002 - the paper's and the file format's name
        A: ArrayLike,
        L: ArrayLike,
        W: ArrayLike,
        C: ArrayLike,
        *,
        B: ArrayLike | None = None,
        Z: ArrayLike | None = None,
        U: ArrayLike | None = None,
        E: ArrayLike | None = None,
        D: ArrayLike | None = None,
        m: int | None = None,
        dt: float | None = None,
    ) -> None:
        if not isinstance(id, str) or not id:
            raise BadInputError(f"subsystem id must be a non-empty string, got {id!r}")
        object.__setattr__(self, "id", id)
        raw: dict[str, Any] = {"A": A, "L": L, "W": W, "C": C, "B": B, "Z": Z, "U": U,
                               "E": E, "D": D}
        owner = f"subsystem {id!r}"
        mats = {k: _as_matrix(raw[k], owner, k) for k in _REQUIRED}
        A = mats["A"]
        if A.shape[0] != A.shape[1]:
            raise DimensionError(f"{owner}, matrix A: expected a square matrix, found {A.shape}")
        n = A.shape[0]
        if n == 0:
            raise DimensionError(f"{owner}, matrix A: a subsystem needs at least one state")
        _check_shape(mats["L"], owner, "L", (n, mats["L"].shape[1]))
        _check_shape(mats["W"], owner, "W", (mats["W"].shape[0], n))
        _check_shape(mats["C"], owner, "C", (mats["C"].shape[0], n))
        p = mats["L"].shape[1]
        q = mats["W"].shape[0]
        l_ = mats["C"].shape[0]
        given = {k: _as_matrix(raw[k], owner, k) for k in _OPTIONAL if raw[k] is not None}
        for k in ("B", "U", "D"):
            if k in given:
                m_k = given[k].shape[1]
                if m is None:
                    m = m_k
                elif m != m_k:
                    raise DimensionError(
                        f"{owner}, matrix {k}: expected {m} columns (reference inputs), "
                        f"found {m_k}"
                    )
        m = 0 if m is None else int(m)
        if m < 0:
            raise BadInputError(f"{owner}: m must be >= 0, got {m}")
        expected = {"B": (n, m), "Z": (q, p), "U": (q, m), "E": (l_, p), "D": (l_, m)}
        for k in _OPTIONAL:
            if k in given:
                _check_shape(given[k], owner, k, expected[k])
                mats[k] = given[k]
            else:
                z = np.zeros(expected[k])
                z.setflags(write=False)
                mats[k] = z
        for k, v in mats.items():
            object.__setattr__(self, k, v)
        object.__setattr__(self, "m", m)
        object.__setattr__(self, "dt", check_time_base(dt, owner))

    @property
    def is_discrete(self) -> bool:
        """Discrete time (``dt > 0``)."""
        return bool(self.dt)

    def with_time_base(self, dt: float | None) -> Subsystem:
        """The same subsystem with the time base ``dt`` (a copy; the matrices are
        shared, they are read-only).

        Parameters
        ----------
        dt : float or None
            As for the constructor.

        Returns
        -------
        Subsystem
        """
        out = object.__new__(Subsystem)
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, "dt", check_time_base(dt, f"subsystem {self.id!r}"))
        return out

    @property
    def n(self) -> int:
        """Number of states."""
        return int(self.A.shape[0])

    @property
    def p(self) -> int:
        """Number of interconnection inputs ``v_i``."""
        return int(self.L.shape[1])

    @property
    def q(self) -> int:
        """Number of interconnection outputs ``w_i``."""
        return int(self.W.shape[0])

    @property
    def l(self) -> int:  # noqa: E743 - the paper's name
        """Number of measurements ``y_i``."""
        return int(self.C.shape[0])

    @property
    def has_feedthrough(self) -> bool:
        """Whether ``Z_i`` or ``E_i`` is nonzero (algebraic paths through ``v_i``)."""
        return bool(np.any(self.Z) or np.any(self.E))

    def matrices(self) -> dict[str, FloatArray]:
        """All nine matrices by name (optional ones filled with zeros).

        Returns
        -------
        dict
            ``{"A": ..., "L": ..., ..., "D": ...}``.

        Examples
        --------
        >>> Subsystem("a", [[-1.0]], [[0.0]], [[1.0]], [[1.0]]).matrices()["Z"].shape
        (1, 1)
        """
        return {k: getattr(self, k) for k in MATRIX_NAMES}

    @classmethod
    def from_statespace(cls, id: str, sys: Any, n_v: int, n_w: int) -> Subsystem:  # noqa: A002
        """A subsystem from a python-control (or any ``A, B, C, D``) state-space model, or
        from a python-control transfer function.

        The first ``n_v`` inputs of ``sys`` are the interconnection inputs ``v`` and the
        rest the references ``r``; the first ``n_w`` outputs are the interconnection
        outputs ``w`` and the rest the measurements ``y``. So ``B = [L B]``,
        ``C = [W; C]`` and ``D = [[Z, U], [E, D]]``.

        Parameters
        ----------
        id : str
        sys : control.StateSpace, control.TransferFunction or object with ``A, B, C, D``
            Continuous or discrete time: the subsystem takes its time base from
            ``sys.dt`` (0 continuous, ``T > 0`` discrete with period ``T``; python-control's
            ``dt=True``, discrete without a period, is refused). A transfer function
            (SISO or MIMO, slycot or not) is realised minimally, its state count the
            McMillan degree (:mod:`retro_lmi.system.transfer`).
        n_v, n_w : int
            Numbers of interconnection inputs and outputs.

        Returns
        -------
        Subsystem

        Raises
        ------
        BadInputError
            A discrete-time system without a sampling period, an improper transfer
            function, or ``n_v``/``n_w`` outside the input/output counts.
        TypeError
            ``sys`` is none of the above.

        Examples
        --------
        >>> import control
        >>> g = control.ss([[-1.0]], [[1.0, 2.0]], [[1.0], [3.0]], [[0.0, 0.0], [0.0, 0.5]])
        >>> s = Subsystem.from_statespace("s", g, n_v=1, n_w=1)
        >>> s.p, s.m, s.q, s.l, float(s.D[0, 0])
        (1, 1, 1, 1, 0.5)
        >>> t = Subsystem.from_statespace("t", control.tf([[[1.0]], [[2.0]]],
        ...                                               [[[1.0, 1.0]], [[1.0, 1.0]]]), 0, 1)
        >>> t.n, t.q, t.l   # 1/(s+1) to w and 2/(s+1) to y: one state
        (1, 1, 1)
        """
        A, B, C, D = statespace_matrices(sys, f"subsystem {id!r}")
        dt = time_base_of(sys, f"subsystem {id!r}")
        n_in, n_out = B.shape[1], C.shape[0]
        if not (0 <= int(n_v) <= n_in and 0 <= int(n_w) <= n_out):
            raise BadInputError(f"subsystem {id!r}: n_v = {n_v} and n_w = {n_w} must lie in "
                                f"0..{n_in} (inputs) and 0..{n_out} (outputs)")
        v, w = int(n_v), int(n_w)
        return cls(id, A, B[:, :v], C[:w, :], C[w:, :], B=B[:, v:], Z=D[:w, :v],
                   U=D[:w, v:], E=D[w:, :v], D=D[w:, v:], m=n_in - v, dt=dt)

    def to_statespace(self) -> Any:
        """The open subsystem as a :class:`control.StateSpace` from ``(v, r)`` to ``(w, y)``.

        The inverse of :meth:`from_statespace` (``n_v = p``, ``n_w = q``); a discrete
        subsystem gives a discrete system with the same ``dt``.

        Returns
        -------
        control.StateSpace
        """
        import control

        B = np.hstack([self.L, self.B])
        C = np.vstack([self.W, self.C])
        D = np.block([[self.Z, self.U], [self.E, self.D]])
        if B.shape[1] == 0:
            B, D = np.zeros((self.n, 1)), np.zeros((C.shape[0], 1))
        if C.shape[0] == 0:
            C, D = np.zeros((1, self.n)), np.zeros((1, B.shape[1]))
        return control.ss(self.A, B, C, D, self.dt or 0, name=self.id)
