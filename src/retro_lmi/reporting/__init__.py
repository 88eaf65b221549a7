"""Self-contained reports of one system: Assumption 1, the four designs, spectra,
residuals and provenance, as one offline HTML file or Markdown with PNG files.

:func:`build_report` computes every section into a :class:`Report` (figures are kept
as PNG bytes); :func:`write_report` renders it with the package's jinja2 templates
(``templates/report.html.j2``, ``templates/report.md.j2``). The HTML embeds its
figures as base64 ``data:`` URIs and its CSS inline: it needs no server, no network
and no JavaScript.

Sections
--------
Every section has exactly one status (:class:`SectionStatus`, in
:attr:`Report.statuses`): the Assumption 1 section the check's verdict, the others
``complete``, ``partial`` or ``skipped``, each with its reason; a note says what was
left out, why, and how to get it.

``inputs``
    The files the report was built from (``build_report(..., inputs={"system": ...,
    "gains": ...})``; the CLI passes its files, a bundled example's file included), each
    with the SHA-256 of its bytes (equal to ``sha256sum FILE``), and the system's
    canonical SHA-256 (:func:`retro_lmi.evidence.system_sha256`).
``network``
    Name, size, coupling graph (drawn with networkx layouts and matplotlib).
``assumption1``
    :func:`~retro_lmi.resilience.check_assumption1` (``exact`` for ``N <= 40``, else
    ``auto``), within :attr:`ReportOptions.budget_s`. With
    :attr:`ReportOptions.certificate` the check is :func:`retro_lmi.api.check` with
    ``certificate=PATH`` (a ``retro-lmi/certificate@1`` file), which
    :func:`retro_lmi.auditor.audit` then re-checks; the section shows the file, its
    SHA-256 and the audit's status and reason.
``designs``
    ``zero``, ``conventional`` (structured LMI), ``naive`` (all ``2^N - 1`` LMIs, only
    where its predicted time fits :attr:`ReportOptions.naive_budget_s`) and
    ``retrofit`` (Riccati, ``Q = R = 1``), or the given gains as conventional (eq. 2)
    and retrofit (eq. 6) gains; each verified over the sub-networks with
    :func:`~retro_lmi.verification.verify_gains` where the predicted time fits
    :attr:`ReportOptions.budget_s`.
``gains``
    Each design's gains H_i as numbers (``repr`` of each float: the gains file's
    numbers), at most :data:`GAINS_MAX_SUBSYSTEMS` subsystems per design and
    :data:`GAINS_MAX_ENTRIES` entries per matrix; the section says what it left out and
    where the rest is (the gains file, named with its SHA-256).
``spectra``
    Error-dynamics eigenvalues of each design over the strongly connected
    sub-networks (at most :data:`SPECTRA_MAX_SUBSETS` of them, and as many as fit
    :attr:`ReportOptions.figure_budget_s`).
``residuals``
    Normalised residual of the attacked subsystem under a unit step attack on its
    first reference (or measurement), for each of the first
    :data:`RESIDUAL_MAX_SUBSYSTEMS` subsystems (as many as fit
    :attr:`ReportOptions.figure_budget_s`), with detection delays; the figure draws
    every design of the delay table, or says per attack why one is left out. The
    horizon is the attack start plus six time constants of the plant's slowest
    full-network mode (5 to 40 s; 10 s when the plant is unstable or not verified).
``provenance``
    Command line, date, platform, and the versions of retro_lmi, python and
    :data:`VERSION_PACKAGES` (``importlib.metadata``; ``not installed`` when absent).

Status of a design
------------------
Every design row has exactly one status (:func:`design_status`, the one function the
table, the summary line and the JSON all use)::

    stable on all N checked sub-networks
    unstable on k of N sub-networks
    undecided on k sub-networks
    failed: <reason>
    skipped: <reason>

``N`` counts the well-posed sub-networks the verification evaluated; ill-posed ones
(no error dynamics exist there) are named after it (``...; 2 ill-posed sub-networks
(I - Z M singular: no error dynamics)``). ``failed`` is only an expected answer of a
synthesis (a retro_lmi exception listed in :data:`DESIGN_FAILURES`: infeasible LMI,
solver failure, undetectable or ill-posed network, failed re-check); any other
exception is a bug and propagates.

Time bounds
-----------
The report predicts the cost of each expensive step and skips it, with the predicted
time in the reason, when it exceeds its budget: the naive design from the number and
size of its LMIs (:data:`NAIVE_SECONDS_PER_LMI`, :data:`NAIVE_SECONDS_PER_ENTRY`),
the conventional design from the nonzeros of its LMI
(:data:`CONVENTIONAL_SECONDS_PER_NNZ2`), verification, spectra and residuals from the
eigenvalue work ``sum d^3`` over the sub-networks (:data:`EIG_SECONDS_PER_CUBE`,
:data:`SECONDS_PER_SUBSET`). The constants were measured on this project's reference
machine (two shared cores) and are documented where they are defined; a prediction can
be off by a factor of about 2, and solver fallbacks (a re-solve by another solver) are
not predicted. Cheap steps (the coupling-graph figure, the local retrofit gains) are not
bounded.

Layout
------
:mod:`~retro_lmi.reporting.options` (:class:`ReportOptions`, the section sizes, the cost
constants), :mod:`~retro_lmi.reporting.results` (:class:`Report`, :class:`DesignRow`,
:class:`ResidualRow`, :func:`design_status`), :mod:`~retro_lmi.reporting.cost` (the
predicted times), one module per computed section
(:mod:`~retro_lmi.reporting.inputs`, :mod:`~retro_lmi.reporting.assumption1`,
:mod:`~retro_lmi.reporting.designs`, :mod:`~retro_lmi.reporting.gains`,
:mod:`~retro_lmi.reporting.spectra`, :mod:`~retro_lmi.reporting.residuals`),
:mod:`~retro_lmi.reporting.status` (one status per section), :mod:`~retro_lmi.reporting.build`
(:func:`build_report`), :mod:`~retro_lmi.reporting.text` (values as text, Markdown
escaping), :mod:`~retro_lmi.reporting.render` (:func:`render_report`) and
:mod:`~retro_lmi.reporting.write` (:func:`write_report`, :func:`format_for_path`). The
figures are drawn by :mod:`retro_lmi.plotting`.

Escaping
--------
Names, ids and messages are escaped in both formats: the HTML by jinja2's autoescape,
the Markdown by :func:`~retro_lmi.reporting.text.md_escape` (``<``, ``>``, ``&`` as
entities; ``|``, backticks, ``*``, ``_``, ``[``, ``]``, ``#`` and backslashes with a
backslash) and, inside code spans, :func:`~retro_lmi.reporting.text.md_code_escape`.
"""

from __future__ import annotations

import logging

from .build import build_report as build_report
from .cost import predict_conventional_seconds as predict_conventional_seconds
from .cost import predict_naive_seconds as predict_naive_seconds
from .options import ATTACK_START_S as ATTACK_START_S
from .options import BRUTE_UP_TO as BRUTE_UP_TO
from .options import CONVENTIONAL_SECONDS_PER_NNZ2 as CONVENTIONAL_SECONDS_PER_NNZ2
from .options import DESIGN_FAILURES as DESIGN_FAILURES
from .options import DESIGN_ORDER as DESIGN_ORDER
from .options import DT_S as DT_S
from .options import EIG_SECONDS_PER_CUBE as EIG_SECONDS_PER_CUBE
from .options import EXACT_UP_TO as EXACT_UP_TO
from .options import GAINS_MAX_ENTRIES as GAINS_MAX_ENTRIES
from .options import GAINS_MAX_SUBSYSTEMS as GAINS_MAX_SUBSYSTEMS
from .options import NAIVE_SECONDS_PER_ENTRY as NAIVE_SECONDS_PER_ENTRY
from .options import NAIVE_SECONDS_PER_LMI as NAIVE_SECONDS_PER_LMI
from .options import RESIDUAL_MAX_SUBSYSTEMS as RESIDUAL_MAX_SUBSYSTEMS
from .options import RUN_SECONDS_PER_STEP_STATE2 as RUN_SECONDS_PER_STEP_STATE2
from .options import SECONDS_PER_SUBSET as SECONDS_PER_SUBSET
from .options import SECTION_IDS as SECTION_IDS
from .options import SECTION_STATUS_KINDS as SECTION_STATUS_KINDS
from .options import SOLVE_SECONDS_PER_CUBE as SOLVE_SECONDS_PER_CUBE
from .options import SPECTRA_MAX_SUBSETS as SPECTRA_MAX_SUBSETS
from .options import STATUS_KINDS as STATUS_KINDS
from .options import THRESHOLD as THRESHOLD
from .options import VERSION_PACKAGES as VERSION_PACKAGES
from .options import Format as Format
from .options import ReportOptions as ReportOptions
from .render import render_report as render_report
from .results import DesignRow as DesignRow
from .results import FloatArray as FloatArray
from .results import Report as Report
from .results import ResidualRow as ResidualRow
from .results import SectionStatus as SectionStatus
from .results import design_status as design_status
from .write import SUFFIXES as SUFFIXES
from .write import format_for_path as format_for_path
from .write import write_report as write_report

__all__ = [
    "DESIGN_FAILURES",
    "STATUS_KINDS",
    "DesignRow",
    "Report",
    "ReportOptions",
    "ResidualRow",
    "SectionStatus",
    "build_report",
    "design_status",
    "format_for_path",
    "predict_conventional_seconds",
    "predict_naive_seconds",
    "render_report",
    "write_report",
]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())
