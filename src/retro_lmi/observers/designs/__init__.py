"""The four observer designs: ``zero``, ``conventional``, ``naive`` and ``retrofit``.

Sign convention: the error feedback is ``H_i (y_hat_i - y_i)``. Error dynamics on a
sub-network ``Sigma_I`` (``e = x_hat - x``):

=============  ==========================================  ===============================
design         gains                                       error dynamics on ``Sigma_I``
=============  ==========================================  ===============================
zero           ``H_i = 0``                                 ``A_cl(I)``
conventional   eq. 2 gains chosen on the full network      ``A_cl(I) + H_I C_cl(I)``
naive          eq. 2 gains from one LMI over all subsets   ``A_cl(I) + H_I C_cl(I)``
retrofit       eq. 6 with local gains (``A_i + H_i C_i``)  ``spec A_cl(I) U spec(A_i + H_i C_i)``
=============  ==========================================  ===============================

``conventional`` has two forms (``method=``):

* ``"structured"`` (default): one LMI on the full network only, with block-diagonal
  ``P = blkdiag(P_i)`` and ``Y = blkdiag(Y_i)``, ``H_i = P_i^{-1} Y_i``:
  ``A_cl^T P + P A_cl + C_cl^T Y^T + Y C_cl + 2 alpha P < 0``. It guarantees the full
  network's eq. 2 observer and nothing else.
* ``"local"``: the local (retrofit) gains used in eq. 2, accepted only if they
  stabilise the full network's eq. 2 error dynamics (the paper's motivating example).

``naive`` writes that LMI for every sub-network ``I`` with the same ``P_i`` and
``Y_i`` (``2^N - 1`` LMIs; see the theory page). Since ``A_cl(I) + H_I C_cl(I)`` is block
triangular over the strongly connected components of ``G[I]`` (as ``A_cl(I)`` is),
``subsets="strongly_connected"`` covers every subset with fewer LMIs; and when
``Z = 0`` the subset error matrices are principal submatrices of the full one
(``A_cl(I)`` and ``C_cl(I) = C_I + E_I M_II W_I`` are principal blocks of the full
ones and ``H`` is block diagonal, so ``(H C_cl)_II = H_I C_cl(I)``), and the
full-network LMI with block-diagonal ``P`` alone suffices (``subsets="full"``).
docs/pages/theory.md states the reduction for ``Z = 0`` and ``E = 0``; ``E`` does not matter.

Every design is verified before it is returned, and a design that is not stable
where it promised raises instead of returning gains:

* ``conventional`` and ``naive`` first run the PBH test on the full network's
  ``(A_cl, C_cl)`` (and ``naive`` on every strongly connected sub-network it covers):
  an unstable mode that no measurement sees makes every observer fail
  (:class:`~retro_lmi.exceptions.NotDetectableError`, naming the subsystem and the
  mode);
* every LMI answer is re-checked at the numeric ``P_i``, ``Y_i`` with
  :func:`retro_lmi.lmi.lmi_recheck` (rounding radius plus the relative margin of
  :func:`retro_lmi.numerics.lmi_holds`): an ``optimal_inaccurate`` status counts only
  when that re-check passes;
* stability on the covered sub-networks is checked structurally: the error matrix of
  ``Sigma_I`` is block triangular over the strongly connected components of ``G[I]``,
  so each diagonal block ``A_cl(C) + H_C C_cl(C)`` is evaluated with
  :func:`retro_lmi.numerics.abscissa_bounds`. Stable means every block proved stable
  (margin 0; the promised decay rate is certified by the LMI). A block proved unstable
  raises :class:`~retro_lmi.exceptions.UnstableDesignError` (naming the sub-network
  and the mode), a block the arithmetic cannot decide
  :class:`~retro_lmi.exceptions.UndecidedError` — unless the re-checked Lyapunov LMI
  (decay ``>= 0``) certifies the block, which then decides;
* ``retrofit``'s local loops ``A_i + H_i C_i`` are proved Hurwitz the same way; its
  promise on every sub-network is the theorem above, under Assumption 1 (not checked
  by the design: run ``retro-lmi check``);
* ``zero`` promises nothing: its error dynamics are the plant's.

Every fallback and retry (solver switched, re-solve after a failed re-check, a
bisection step the solvers could not answer, a tenfold margin in the local LMIs) is
listed in :attr:`Design.notes`, and the verification in :attr:`Design.verification`.

One design per module: :mod:`~retro_lmi.observers.designs.zero`,
:mod:`~retro_lmi.observers.designs.conventional`, :mod:`~retro_lmi.observers.designs.naive`,
:mod:`~retro_lmi.observers.designs.retrofit`; their shared parts are the result
(:mod:`~retro_lmi.observers.designs.base`), the sub-network error dynamics
(:mod:`~retro_lmi.observers.designs.subnetworks`) and the block-diagonal LMIs
(:mod:`~retro_lmi.observers.designs.block_lmi`). Every design name this module had before the
split is still importable from it (a test that substitutes a function patches the part
that looks it up, e.g. :mod:`~retro_lmi.observers.designs.block_lmi` for ``solve``).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from ...exceptions import InvalidOptionError
from ...system import Network
from ..gain import LocalGain as LocalGain
from ..local import DEFAULT_EPS as DEFAULT_EPS
from ..local import local_gains as local_gains
from ..regions import Region as Region
from .base import DESIGNS as DESIGNS
from .base import Design as Design
from .base import DesignMethod as DesignMethod
from .base import LocalMethod as LocalMethod
from .block_lmi import DEFAULT_LMI_MAX_GAIN as DEFAULT_LMI_MAX_GAIN
from .block_lmi import MAX_DECAY_BRACKET as MAX_DECAY_BRACKET
from .conventional import conventional_design as conventional_design
from .naive import NAIVE_BYTES_PER_COEFFICIENT as NAIVE_BYTES_PER_COEFFICIENT
from .naive import NAIVE_MAX_SUBSYSTEMS as NAIVE_MAX_SUBSYSTEMS
from .naive import NAIVE_SUBSETS as NAIVE_SUBSETS
from .naive import naive_design as naive_design
from .naive import naive_memory_estimate as naive_memory_estimate
from .retrofit import retrofit_design as retrofit_design
from .subnetworks import MODE_SHARE as MODE_SHARE
from .zero import zero_design as zero_design

__all__ = [
    "DESIGNS",
    "Design",
    "DesignMethod",
    "conventional_design",
    "design",
    "naive_design",
    "naive_memory_estimate",
    "retrofit_design",
    "zero_design",
]


def design(network: Network, name: DesignMethod, /, **options: Any) -> Design:
    """Run one of the four designs by name (``zero``, ``conventional``, ``naive``,
    ``retrofit``) with its keyword options.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> design(radial_feeder(2), "zero").name
    'zero'
    """
    funcs: dict[str, Callable[..., Design]] = {
        "zero": zero_design, "conventional": conventional_design,
        "naive": naive_design, "retrofit": retrofit_design,
    }
    if name not in funcs:
        raise InvalidOptionError(f"design {name!r}: use {', '.join(DESIGNS)}")
    try:
        return funcs[name](network, **options)
    except TypeError as exc:
        if "unexpected keyword" in str(exc):
            raise InvalidOptionError(f"design {name!r}: {exc}") from None
        raise
