"""Assumption 1 (resilience to disconnection): exact check, brute force, certificate.

Assumption 1 asks that every sub-network ``Sigma_I`` (``I`` nonempty, the others
disconnected) is well-posed and internally stable.

Exact check
    Order the strongly connected components of the induced coupling graph ``G[I]``
    topologically: ``I - Z_I M_II`` and ``A_cl(I)`` are then block triangular and their
    diagonal blocks are those of the components. So ``Sigma_I`` is well-posed and
    stable iff each strongly connected component of ``G[I]`` is, and it suffices to
    check the strongly connected induced subgraphs (connected ones for symmetric
    coupling): ``N(N+1)/2`` of them on a radial feeder instead of ``2^N - 1``. The
    worst spectral abscissa over all subsets is attained on one of them, and so is
    every smallest unstable subset (a smallest unstable subset cannot have a smaller
    unstable component, so it is strongly connected).
Brute force
    The literal enumeration of all ``2^N - 1`` subsets, in chunks of bitmasks.
Certificate
    Without algebraic loops (every ``Z_i = 0``), ``A_cl(I)`` is the principal block
    submatrix of ``A_cl`` of the full network. A block-diagonal ``P = blkdiag(P_i) > 0``
    with ``A_cl^T P + P A_cl < 0`` certifies every subset at once, because
    ``(A_cl^T P + P A_cl)_II = A_cl(I)^T P_I + P_I A_cl(I)`` for block-diagonal ``P``
    and a principal submatrix of a negative definite matrix is negative definite. A
    certificate that fails proves nothing; then the exact check decides.

Numerical conventions
    ``Sigma_I`` counts as stable when its spectral abscissa is ``< -margin``
    (default ``margin = 1e-9``: a marginal eigenvalue is not certified stable), and as
    well-posed when the reciprocal condition number of ``I - Z_I M_II`` exceeds
    :data:`~retro_lmi.system.WELL_POSED_RTOL`.

Layout
    :mod:`~retro_lmi.resilience.report` (:class:`Assumption1Report`),
    :mod:`~retro_lmi.resilience.summary` (:class:`SubsetSummary`, the mergeable subset
    summary, also used by :mod:`retro_lmi.verification`),
    :mod:`~retro_lmi.resilience.runner` (chunks, checkpoints, budgets, progress),
    :mod:`~retro_lmi.resilience.margin` (the certified margin of an enumeration),
    :mod:`~retro_lmi.resilience.routes` (exact, brute force,
    ``auto``), :mod:`~retro_lmi.resilience.certificates` (Lyapunov, dissipativity;
    their LMI building blocks are in :mod:`retro_lmi.lmi`), and the search route for
    large networks: :mod:`~retro_lmi.resilience.search` (parts, branch and bound),
    :mod:`~retro_lmi.resilience.witness` (sets, minimal witnesses),
    :mod:`~retro_lmi.resilience.bounds` (certificates with a decay rate),
    :mod:`~retro_lmi.resilience.search_state` (checkpoint),
    :mod:`~retro_lmi.resilience.patterns` (the pattern certificate) and
    :mod:`~retro_lmi.resilience.search_report`. Importing this package
    loads no solver: cvxpy is imported only when a certificate is solved.
"""

from __future__ import annotations

from ..numerics import DEFAULT_MARGIN as DEFAULT_MARGIN
from .certificates import DissipativityCertificate as DissipativityCertificate
from .certificates import LyapunovCertificate as LyapunovCertificate
from .certificates import dissipativity_certificate as dissipativity_certificate
from .certificates import lyapunov_certificate as lyapunov_certificate
from .patterns import MAX_CLUSTER as MAX_CLUSTER
from .patterns import PatternCertificate as PatternCertificate
from .patterns import pattern_certificate as pattern_certificate
from .report import Assumption1Report as Assumption1Report
from .routes import AUTO_EXACT_FIRST_S as AUTO_EXACT_FIRST_S
from .routes import AUTO_MAX_SUBSETS as AUTO_MAX_SUBSETS
from .routes import BRUTE_CHUNK as BRUTE_CHUNK
from .routes import EXACT_CHUNK as EXACT_CHUNK
from .routes import METHODS as METHODS
from .routes import SECONDS_PER_SUBSET as SECONDS_PER_SUBSET
from .routes import SECONDS_PER_UNIT_FLOOR as SECONDS_PER_UNIT_FLOOR
from .routes import Method as Method
from .routes import check_assumption1 as check_assumption1
from .routes import check_brute_force as check_brute_force
from .routes import check_exact as check_exact
from .runner import CHECKPOINT_FORMAT as CHECKPOINT_FORMAT
from .runner import CHUNK_COST as CHUNK_COST
from .search import check_search as check_search
from .search_state import SEARCH_CHECKPOINT_FORMAT as SEARCH_CHECKPOINT_FORMAT
from .summary import MAX_LISTED as MAX_LISTED
from .summary import WORST_DECIMALS as WORST_DECIMALS
from .summary import Subset as Subset
from .summary import SubsetSummary as SubsetSummary
from .summary import summarise_mask_range as summarise_mask_range
from .summary import summarise_values as summarise_values
from .witness import Witness as Witness

__all__ = [
    "DEFAULT_MARGIN",
    "Assumption1Report",
    "DissipativityCertificate",
    "LyapunovCertificate",
    "check_assumption1",
    "check_brute_force",
    "check_exact",
    "PatternCertificate",
    "check_search",
    "pattern_certificate",
    "dissipativity_certificate",
    "lyapunov_certificate",
]
