"""Independent numpy forms of the model for the tests (no library code): the closed
loop of a sub-network from the raw matrices of its subsystems and couplings."""

from __future__ import annotations

import numpy as np
import scipy.linalg as sla

from retro_lmi.system import Network


def acl_by_hand(net: Network, members: tuple[int, ...]) -> np.ndarray | None:
    """``A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I`` from the raw matrices (None
    when ``I - Z_I M_II`` is singular: the sub-network is ill-posed)."""
    subs = [net.subsystems[k] for k in members]
    A = sla.block_diag(*[s.A for s in subs])
    L = sla.block_diag(*[s.L for s in subs])
    W = sla.block_diag(*[s.W for s in subs])
    Z = sla.block_diag(*[s.Z for s in subs])
    rows = []
    for i in members:
        row = []
        for j in members:
            M = net.couplings.get((net.ids[i], net.ids[j]))
            p, q = net.subsystems[i].L.shape[1], net.subsystems[j].W.shape[0]
            row.append(np.zeros((p, q)) if M is None else np.asarray(M, dtype=float))
        rows.append(row)
    Mb = np.block(rows)
    phi = np.eye(Z.shape[0]) - Z @ Mb
    if np.linalg.matrix_rank(phi) < phi.shape[0]:
        return None
    return A + L @ Mb @ np.linalg.solve(phi, W)
