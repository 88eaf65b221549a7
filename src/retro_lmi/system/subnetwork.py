"""The sub-network ``Sigma_I`` of a network and its closed-loop maps.

With the stacked blocks over ``I``::

    w_I     = (I - Z_I M_II)^{-1} (W_I x_I + U_I r_I)
    A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I
    C_cl(I) = C_I + E_I M_II (I - Z_I M_II)^{-1} W_I
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING, Any

import networkx as nx
import numpy as np
from numpy.typing import NDArray

from .. import numerics as _policy
from ..exceptions import IllPosedError
from .matrices import FloatArray

if TYPE_CHECKING:
    from .network import Network

__all__ = ["WELL_POSED_RTOL", "SubNetwork"]

#: Below this reciprocal condition number of ``I - Z_I M_II`` the exact determinant
#: decides well-posedness (see :mod:`retro_lmi.numerics`).
WELL_POSED_RTOL = _policy.WELL_POSED_RTOL


@dataclass(frozen=True, eq=False)
class SubNetwork:
    """The sub-network ``Sigma_I`` of a :class:`Network`.

    Build it with :meth:`Network.subnetwork`. Stacked blocks over ``I`` are available
    as attributes ``A``, ``L``, ``W``, ``Z``, ``C``, ``E``, ``B``, ``U``, ``D`` and
    ``M`` (``M_II``).
    """

    network: Network
    members: tuple[int, ...]

    def __getstate__(self) -> dict[str, Any]:
        """The fields only: the cached blocks and closed-loop maps are recomputed on
        use after unpickling (pickling a used sub-network costs its network's size)."""
        return {"network": self.network, "members": self.members}

    @property
    def ids(self) -> tuple[str, ...]:
        """Ids of the members, in stacking order."""
        return tuple(self.network.ids[k] for k in self.members)

    @cached_property
    def _idx(self) -> dict[str, NDArray[np.int64]]:
        return {k: self.network.signal_indices(self.members, k) for k in "npqlm"}

    def _block(self, name: str, rows: str, cols: str) -> FloatArray:
        full = self.network.sparse[name]
        return np.asarray(full[self._idx[rows]][:, self._idx[cols]].toarray())

    @cached_property
    def A(self) -> FloatArray:  # noqa: N802
        """Stacked ``A_I``."""
        return self._block("A", "n", "n")

    @cached_property
    def L(self) -> FloatArray:  # noqa: N802
        """Stacked ``L_I``."""
        return self._block("L", "n", "p")

    @cached_property
    def W(self) -> FloatArray:  # noqa: N802
        """Stacked ``W_I``."""
        return self._block("W", "q", "n")

    @cached_property
    def Z(self) -> FloatArray:  # noqa: N802
        """Stacked ``Z_I``."""
        return self._block("Z", "q", "p")

    @cached_property
    def C(self) -> FloatArray:  # noqa: N802
        """Stacked ``C_I``."""
        return self._block("C", "l", "n")

    @cached_property
    def E(self) -> FloatArray:  # noqa: N802
        """Stacked ``E_I``."""
        return self._block("E", "l", "p")

    @cached_property
    def B(self) -> FloatArray:  # noqa: N802
        """Stacked ``B_I``."""
        return self._block("B", "n", "m")

    @cached_property
    def U(self) -> FloatArray:  # noqa: N802
        """Stacked ``U_I``."""
        return self._block("U", "q", "m")

    @cached_property
    def D(self) -> FloatArray:  # noqa: N802
        """Stacked ``D_I``."""
        return self._block("D", "l", "m")

    @cached_property
    def M(self) -> FloatArray:  # noqa: N802
        """``M_II``: couplings among the members (``p_I x q_I``)."""
        return self._block("M", "p", "q")

    @cached_property
    def phi(self) -> FloatArray:
        """``I - Z_I M_II``."""
        return np.eye(self.Z.shape[0]) - self.Z @ self.M

    def well_posedness_rcond(self) -> float:
        """Reciprocal 2-norm condition number of ``I - Z_I M_II`` (1.0 when empty)."""
        if self.phi.size == 0:
            return 1.0
        s = np.linalg.svd(self.phi, compute_uv=False)
        return float(s[-1] / s[0]) if s[0] > 0 else 0.0

    def is_well_posed(self, rtol: float | None = WELL_POSED_RTOL) -> bool:
        """Whether ``I - Z_I M_II`` is invertible.

        By structure first (an acyclic channel graph of ``Z_I M_II`` makes it unit
        triangular after a permutation), then by its singular values
        (``sigma_min / sigma_max > rtol``), and below that threshold by its exact
        determinant in rational arithmetic (:mod:`retro_lmi.numerics`).

        Parameters
        ----------
        rtol : float, optional
            Threshold on ``sigma_min / sigma_max`` (default: the size-relative
            :func:`~retro_lmi.numerics.singular_rtol`).
        """
        if self.phi.size == 0:
            return True
        if _policy.structurally_invertible(self.Z != 0, self.M != 0):
            return True
        thr = max(_policy.singular_rtol(self.phi.shape[0]),
                  _policy.WELL_POSED_RTOL if rtol is None else rtol)
        rc = self.well_posedness_rcond()
        if rc > thr or rc > _policy.singular_rtol(self.phi.shape[0]):
            return True
        from ..exact import exact_det_is_zero  # python-flint, loaded when needed

        return exact_det_is_zero(self.Z, self.M) is False

    def _solve_phi(self, rhs: FloatArray) -> FloatArray:
        if not self.is_well_posed():
            raise IllPosedError(
                f"sub-network {list(self.ids)} is ill-posed: I - Z_I M_II is singular "
                f"(rcond = {self.well_posedness_rcond():.3g}; exact determinant 0 or not "
                "computable)"
            )
        if rhs.shape[0] == 0:
            return rhs.copy()
        return np.asarray(np.linalg.solve(self.phi, rhs), dtype=float)

    @cached_property
    def w_map(self) -> tuple[FloatArray, FloatArray]:
        """``(Gx, Gr)`` with ``w_I = Gx x_I + Gr r_I``: ``Gx = Phi^{-1} W_I``,
        ``Gr = Phi^{-1} U_I``."""
        return self._solve_phi(self.W), self._solve_phi(self.U)

    @cached_property
    def A_cl(self) -> FloatArray:  # noqa: N802
        """``A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I``."""
        return self.A + self.L @ self.M @ self.w_map[0]

    @cached_property
    def B_cl(self) -> FloatArray:  # noqa: N802
        """``B_I + L_I M_II (I - Z_I M_II)^{-1} U_I`` (reference input)."""
        return self.B + self.L @ self.M @ self.w_map[1]

    @cached_property
    def C_cl(self) -> FloatArray:  # noqa: N802
        """``C_cl(I) = C_I + E_I M_II (I - Z_I M_II)^{-1} W_I``."""
        return self.C + self.E @ self.M @ self.w_map[0]

    @cached_property
    def D_cl(self) -> FloatArray:  # noqa: N802
        """``D_I + E_I M_II (I - Z_I M_II)^{-1} U_I`` (reference feedthrough)."""
        return self.D + self.E @ self.M @ self.w_map[1]

    def blocks(self) -> list[tuple[int, ...]]:
        """The strongly connected components of the coupling graph restricted to the
        members (network positions), in a topological order of the condensation:
        ``A_cl(I)`` is block triangular over them."""
        g = self.network.graph.subgraph(self.members)
        cond = nx.condensation(g)
        return [tuple(sorted(int(x) for x in cond.nodes[c]["members"]))
                for c in nx.topological_sort(cond)]

    def abscissa_bounds(self, margin: float = 0.0) -> _policy.AbscissaBounds:
        """Spectral abscissa of ``A_cl(I)`` with an enclosure, evaluated block by block
        over :meth:`blocks` (the largest over the diagonal blocks), see
        :func:`retro_lmi.numerics.abscissa_bounds`."""
        vals, los, ups, conds = [], [], [], []
        for blk in self.blocks():
            sub = self.network.subnetwork(blk)
            b = _policy.abscissa_bounds(sub.A_cl[None], margin=margin)
            vals.append(b.value[0])
            los.append(b.lower[0])
            ups.append(b.upper[0])
            conds.append(b.condition[0])
        return _policy.AbscissaBounds(np.array([max(vals)]), np.array([max(los)]),
                                      np.array([max(ups)]), np.array([max(conds)]))

    def spectral_abscissa(self) -> float:
        """Largest real part of the eigenvalues of ``A_cl(I)``, taken over the diagonal
        blocks of its strongly connected components (exact block triangular structure;
        eigenvalues of a whole non-normal cascade can be far off)."""
        return float(self.abscissa_bounds().value[0])

    def signal_names(self, size: str, prefix: str) -> list[str]:
        """``prefix[id][k]`` for each member ``id`` (in stacking order) and each component
        ``k`` of its signal of dimension ``size`` (``"n"``, ``"p"``, ``"q"``, ``"l"`` or
        ``"m"``): the python-control signal names of :meth:`to_statespace` and of the
        observers (:mod:`retro_lmi.observers.realize`), so that the two connect by name.

        Examples
        --------
        >>> from retro_lmi.generators import radial_feeder
        >>> radial_feeder(2).subnetwork().signal_names("l", "y")
        ['y[s1][0]', 'y[s2][0]']
        """
        out = []
        for k in self.members:
            s = self.network.subsystems[k]
            out += [f"{prefix}[{s.id}][{j}]" for j in range(getattr(s, size))]
        return out

    def to_statespace(self) -> Any:
        """``Sigma_I`` as a :class:`control.StateSpace` from ``r_I`` to ``y_I``.

        The state is ``x_I``. Raises :class:`IllPosedError` when ill-posed.

        Returns
        -------
        control.StateSpace
            ``(A_cl, B_cl, C_cl, D_cl)``, named ``Sigma_{ids}``, with the signal names
            of :meth:`signal_names`: inputs ``r[id][k]``, outputs ``y[id][k]``, states
            ``x[id][k]``. A system with no reference inputs gets one zero input column,
            named ``no_reference``, so that python-control accepts it.

        Examples
        --------
        >>> from retro_lmi.system import Network, Subsystem
        >>> s = Subsystem("a", [[-2.0]], [[0.0]], [[0.0]], [[1.0]], B=[[2.0]])
        >>> sys = Network([s]).subnetwork().to_statespace()
        >>> float(sys.dcgain())
        1.0
        """
        import control

        B, D = self.B_cl, self.D_cl
        inputs = self.signal_names("m", "r")
        if B.shape[1] == 0:
            B = np.zeros((B.shape[0], 1))
            D = np.zeros((D.shape[0], 1))
            inputs = ["no_reference"]
        sysname = "Sigma_{" + ",".join(self.ids) + "}"
        return control.ss(self.A_cl, B, self.C_cl, D, self.network.dt or 0, name=sysname,
                          inputs=inputs,
                          outputs=self.signal_names("l", "y"),
                          states=self.signal_names("n", "x"))
