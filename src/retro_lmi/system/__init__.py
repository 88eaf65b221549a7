"""The interconnected-system model: subsystems, couplings and sub-networks.

N linear subsystems (eq. 1 of Sasahara et al., attack inputs aside)::

    x_i' = A_i x_i + L_i v_i + B_i r_i        (state,  n_i)
    w_i  = W_i x_i + Z_i v_i + U_i r_i        (interconnection output, q_i)
    y_i  = C_i x_i + E_i v_i + D_i r_i        (measurement, l_i)
    v_i  = sum_j M_ij w_j                     (interconnection input, p_i)

For a nonempty subset ``I`` the sub-network ``Sigma_I`` keeps the subsystems in ``I`` and
sets ``w_j = 0`` for ``j`` outside ``I``. With the stacked blocks over ``I``::

    w_I     = (I - Z_I M_II)^{-1} (W_I x_I + U_I r_I)
    A_cl(I) = A_I + L_I M_II (I - Z_I M_II)^{-1} W_I
    C_cl(I) = C_I + E_I M_II (I - Z_I M_II)^{-1} W_I

:class:`Subsystem` and :class:`Network` are frozen and validated at construction;
:meth:`Network.subnetwork` returns a :class:`SubNetwork` holding ``Sigma_I``.

Modules: :mod:`~retro_lmi.system.matrices` (matrix names, validation, block stacking),
:mod:`~retro_lmi.system.subsystem`, :mod:`~retro_lmi.system.network` (couplings,
stacks, coupling graph), :mod:`~retro_lmi.system.subnetwork` (``Sigma_I`` and its
closed-loop maps).
"""

from __future__ import annotations

import logging

from .discretize import DISCRETIZE_METHODS, DiscretizeMethod, SamplingWarning, discretize

# the private names (imported "as" themselves) are names of the former single module
# that other modules import and that stay importable from here
from .matrices import _OPTIONAL as _OPTIONAL
from .matrices import _REQUIRED as _REQUIRED
from .matrices import MATRIX_NAMES as MATRIX_NAMES
from .matrices import FloatArray as FloatArray
from .matrices import _as_matrix as _as_matrix
from .matrices import _check_shape as _check_shape
from .matrices import block_diag
from .network import Network
from .network import _normalise_couplings as _normalise_couplings
from .subnetwork import WELL_POSED_RTOL, SubNetwork
from .subsystem import Subsystem

__all__ = [
    "DISCRETIZE_METHODS",
    "WELL_POSED_RTOL",
    "DiscretizeMethod",
    "SamplingWarning",
    "Network",
    "SubNetwork",
    "Subsystem",
    "block_diag",
    "discretize",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())
