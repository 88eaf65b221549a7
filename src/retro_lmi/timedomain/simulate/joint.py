"""The joint plant + observer system of one topology, in continuous time, and its
exact discretisation for inputs held over a step (the ramp and sine terms are added by
:mod:`retro_lmi.timedomain.simulate.exact`).

The joint state is ``z = [x; x_hat]`` (eq. 2) or ``[x; x_hat; chi]`` (retrofit); the
joint input ``u = [r (m), a_r (m), a_x (n), a_w (q), a_y (l), noise_y (l), noise_x (n)]``
(the attacks and the noise on each channel); ``z' = F z + G u``, and every output
group (``y``, ``w``, ``y_hat``, ``w_hat``, ``residual``) is ``Cz[key] z + Du[key] u``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import NDArray

from ...observers.realize import Kind, observer
from ...system import Network

__all__ = ["DROP_TOL", "SPARSE_DENSITY", "JointMatrices", "augmented_expm", "discretise",
           "flush_subnormal", "joint_matrices", "stepper"]

FloatArray = NDArray[np.float64]
#: Entries of the discretised matrices below this fraction of the largest are dropped.
DROP_TOL = 1e-17
#: exp(F h) is stepped as a sparse matrix when its density is below this.
SPARSE_DENSITY = 0.3


@dataclass
class JointMatrices:
    """Continuous-time joint matrices of one topology."""

    F: FloatArray
    G: FloatArray
    Cz: dict[str, FloatArray]
    Du: dict[str, FloatArray]


def _topology_network(network: Network, connected: frozenset[str]) -> Network:
    cpl = {k: v for k, v in network.couplings.items() if k[0] in connected and k[1] in
           connected}
    return Network(network.subsystems, cpl, name=network.name)


def joint_matrices(network: Network, connected: frozenset[str],
                   gains: Mapping[str, FloatArray], kind: Kind,
                   observer_connected: frozenset[str] | None = None) -> JointMatrices:
    """The joint plant + observer matrices with the subsystems ``connected`` coupled
    in the plant (the others run as islands) and ``observer_connected`` coupled in the
    observer.

    Parameters
    ----------
    network : Network
    connected : frozenset of str
        The connected subsystems of the plant.
    gains : mapping
        ``{id: H_i}``.
    kind : {"eq2", "retrofit"}
        The observer (see :func:`retro_lmi.observers.realize.observer`).
    observer_connected : frozenset of str, optional
        The subsystems whose observers exchange ``w_hat`` (default ``connected``: the
        detection unit is reconfigured with the plant, the separation of
        :mod:`retro_lmi.timedomain.simulate`). The full set models a detection unit that is not
        reconfigured after a cut (``after_cut="unchanged"``).

    Returns
    -------
    JointMatrices
    """
    net = _topology_network(network, connected)
    net_obs = net if observer_connected is None or observer_connected == connected else \
        _topology_network(network, observer_connected)
    sub = net.subnetwork()
    Acl, Bcl, Ccl, Dcl = sub.A_cl, sub.B_cl, sub.C_cl, sub.D_cl
    Gx, Gr = sub.w_map
    phi_inv = np.linalg.inv(sub.phi) if sub.phi.size else np.zeros((0, 0))
    Lw = sub.L @ sub.M @ phi_inv          # a_w -> x'
    Ew = sub.E @ sub.M @ phi_inv          # a_w -> y
    obs = observer(net_obs, gains, kind=kind)
    Ao, Bo, Co, Do = obs.A, obs.B, obs.C, obs.D
    d = network.dims
    n, l_, q, m = d["n"], d["l"], d["q"], d["m"]
    no = n * (2 if kind == "retrofit" else 1)
    Boy, Bor = Bo[:, :l_], Bo[:, l_:]
    Doy, Dor = Do[:, :l_], Do[:, l_:]
    # inputs u = [r (m), a_r (m), a_x (n), a_w (q), a_y (l), noise_y (l), noise_x (n)]
    Ir, In, Il = np.eye(m), np.eye(n), np.eye(l_)
    Zn = np.zeros
    Gp = np.hstack([Bcl, Bcl @ Ir, In, Lw, Zn((n, l_)), Zn((n, l_)), In])
    Yu = np.hstack([Dcl, Dcl, Zn((l_, n)), Ew, Il, Il, Zn((l_, n))])  # y = Ccl x + Yu u
    Go = Boy @ Yu
    Go[:, :m] += Bor
    F = np.block([[Acl, Zn((n, no))], [Boy @ Ccl, Ao]])
    G = np.vstack([Gp, Go])
    # outputs as z -> , u -> maps
    Cz = {
        "y": np.hstack([Ccl, Zn((l_, no))]),
        "w": np.hstack([Gx, Zn((q, no))]),
    }
    Du = {
        "y": Yu,
        "w": np.hstack([Gr, Gr, Zn((q, n)), phi_inv if q else Zn((0, 0)), Zn((q, l_)),
                        Zn((q, l_)), Zn((q, n))]) if q else Zn((0, G.shape[1])),
    }
    for key, sl in (("y_hat", obs.output_slice("y_hat")),
                    ("w_hat", obs.output_slice("w_hat")),
                    ("residual", obs.output_slice("residual"))):
        Cz[key] = np.hstack([Doy[sl] @ Ccl, Co[sl]])
        du = Doy[sl] @ Yu
        du[:, :m] += Dor[sl]
        Du[key] = du
    return JointMatrices(F, G, Cz, Du)


def discretise(topo: JointMatrices, h: float, cols: tuple[int, ...]
               ) -> tuple[FloatArray, FloatArray]:
    """``(exp(F h), int_0^h exp(F s) ds G[:, cols])``: the exact step of length ``h``
    for the input columns ``cols`` held over the step."""
    G = topo.G[:, list(cols)]
    nz, nu = topo.F.shape[0], G.shape[1]
    aug = np.zeros((nz + nu, nz + nu))
    aug[:nz, :nz] = topo.F * h
    aug[:nz, nz:] = G * h
    E = augmented_expm(aug)
    return (np.ascontiguousarray(E[:nz, :nz]), np.ascontiguousarray(E[:nz, nz:]))


def augmented_expm(aug: FloatArray) -> FloatArray:
    """``exp(aug)`` of an augmented (Van Loan) matrix, with the entries below
    :data:`DROP_TOL` of the largest set to zero."""
    if aug.shape[0] >= 200 and np.count_nonzero(aug) < 0.05 * aug.size:
        import scipy.sparse as sp
        import scipy.sparse.linalg as spla

        E = spla.expm(sp.csc_matrix(aug)).toarray()
    else:
        E = sla.expm(aug)
    # entries below DROP_TOL of the largest are set to zero: below double precision
    # relative to the O(1) diagonal of exp(F h), so harmless, and it keeps subnormal
    # numbers out of the products (they are an order of magnitude slower) and makes
    # exp(F h) of a sparse network banded, so that it is stepped as a sparse matrix
    scale = float(np.abs(E).max())
    E[np.abs(E) < DROP_TOL * scale] = 0.0
    return E


def stepper(Phi: FloatArray) -> Any:
    """``Phi`` as a CSR matrix when it is sparse enough to step faster that way."""
    if Phi.shape[0] >= 64 and np.count_nonzero(Phi) < SPARSE_DENSITY * Phi.size:
        import scipy.sparse as sp

        return sp.csr_matrix(Phi)
    return Phi


def flush_subnormal(z: FloatArray) -> None:
    """Set entries below 1e-280 in magnitude to zero (subnormals are slow)."""
    z[np.abs(z) < 1e-280] = 0.0
