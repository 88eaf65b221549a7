"""The Assumption 1 section: the check (``exact`` up to
:data:`~retro_lmi.reporting.options.EXACT_UP_TO` subsystems, else ``auto``) and, when
:attr:`ReportOptions.certificate` names a file, the certificate the check writes there
(``retro-lmi/certificate@1``) and the independent audit of that file.

The check with a certificate is :func:`retro_lmi.api.check` (``certificate=PATH``);
the audit is :func:`retro_lmi.auditor.audit`, a second program that reads only the
system and the certificate. The section shows the certificate's path, its SHA-256
(of the file's bytes, as ``sha256sum``) and the audit's status with its reason.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..resilience import Assumption1Report, check_assumption1
from ..system import Network
from .inputs import file_sha256
from .options import EXACT_UP_TO, ReportOptions

if TYPE_CHECKING:  # pragma: no cover - the annotation only
    from ..resilience import Method

__all__ = ["assumption1_section"]

#: What the audit's statuses mean (``retro_lmi.auditor.AuditResult.status``).
AUDIT_MEANING = {
    "valid": "the audit confirms the certificate for this system",
    "invalid": "the audit rejects the certificate: it does not prove the verdict for "
               "this system",
    "undecided": "the audit could not decide the certificate",
}


def _system_source(network: Network, system_path: str | os.PathLike[str] | None) -> Any:
    """What the audit reads: the system file when there is one (the audit then reads
    the same bytes the report hashed), else the system as a ``retro-lmi/system@1``
    dict."""
    if system_path is not None:
        return os.fspath(system_path)
    from ..io import system_to_dict

    return system_to_dict(network)


def assumption1_section(network: Network, options: ReportOptions, *,
                        system_path: str | os.PathLike[str] | None = None
                        ) -> tuple[Assumption1Report, dict[str, Any] | None]:
    """Check Assumption 1, and write and audit its certificate when asked.

    Parameters
    ----------
    network : Network
    options : ReportOptions
        ``budget_s`` bounds the check; ``certificate`` (a path or None) is where the
        certificate is written.
    system_path : path-like, optional
        The system file the network was read from (what the audit reads; without one
        the audit reads the network as a system dict).

    Returns
    -------
    report : Assumption1Report
    certificate : dict or None
        None when no certificate was asked for; else ``path``, ``name``, ``written``
        and either ``error`` (not written: why, and what to try) or ``sha256``,
        ``bytes``, ``audit_status`` (valid | invalid | undecided), ``audit_exit_code``,
        ``audit_reason`` and ``audit_meaning``.

    Raises
    ------
    OSError
        The certificate file cannot be written or read back.
    """
    method: Method = "exact" if network.N <= EXACT_UP_TO else "auto"
    a1 = check_assumption1(network, method=method, budget=options.budget_s,
                           margin=options.margin)
    if options.certificate is None:
        return a1, None
    # The evidence API (issue 20): evidence.write_certificate writes the
    # retro-lmi/certificate@1 file of the verdict; audit.audit(system, certificate)
    from ..auditor import audit
    from ..evidence import write_certificate
    from ..exceptions import InvalidOptionError

    path = Path(options.certificate)
    try:
        write_certificate(path, network, a1, margin=options.margin, budget=options.budget_s)
        a1.certificate = os.fspath(path)
    except (InvalidOptionError, TimeoutError) as exc:
        # the check ran but its certificate could not be written (an enumeration too
        # large to list, or the enclosures ran out of time): as retro-lmi check, the
        # verdict stands and the section says why there is no file
        return a1, {"path": os.fspath(path), "name": path.name, "written": False,
                    "error": str(exc)}
    result = audit(_system_source(network, system_path), os.fspath(path))
    status = str(result.status)
    info = {"path": os.fspath(path), "name": path.name, "written": True,
            "sha256": file_sha256(path), "bytes": path.stat().st_size,
            "audit_status": status, "audit_exit_code": int(result.exit_code),
            "audit_reason": str(result.reason),
            "audit_meaning": AUDIT_MEANING.get(status, f"audit status {status!r}")}
    return a1, info
