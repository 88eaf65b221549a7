"""retro_lmi: disconnection-aware attack detection for networked control systems.

Implements Sasahara, Ishizaki, Imura, Sandberg, *Disconnection-aware Attack Detection
in Networked Control Systems*: the interconnected-system model, the Assumption 1
(resilience to disconnection) checker, and observer designs compared under every
disconnection pattern.
"""

from __future__ import annotations

from . import api as api
from .api import check as check
from .api import cigre_lv_five as cigre_lv_five
from .api import design as design
from .api import grid_from_pandapower as grid_from_pandapower
from .api import report as report
from .api import verify as verify
from .exceptions import BadInputError as BadInputError
from .exceptions import DimensionError as DimensionError
from .exceptions import FormatError as FormatError
from .exceptions import IllPosedError as IllPosedError
from .exceptions import InaccurateSolutionWarning as InaccurateSolutionWarning
from .exceptions import InfeasibleError as InfeasibleError
from .exceptions import InvalidOptionError as InvalidOptionError
from .exceptions import NotDetectableError as NotDetectableError
from .exceptions import RetroLMIError as RetroLMIError
from .exceptions import SolverError as SolverError
from .exceptions import VerificationError as VerificationError
from .io import load_example as load_example
from .io import read_gains as read_gains
from .io import read_system as read_system
from .io import write_gains as write_gains
from .io import write_system as write_system
from .resilience import Assumption1Report as Assumption1Report
from .resilience import check_assumption1 as check_assumption1
from .resilience import check_brute_force as check_brute_force
from .resilience import check_exact as check_exact
from .resilience import lyapunov_certificate as lyapunov_certificate
from .subsets import strongly_connected_subsets as strongly_connected_subsets
from .system import Network as Network
from .system import SamplingWarning as SamplingWarning
from .system import SubNetwork as SubNetwork
from .system import Subsystem as Subsystem
from .system import discretize as discretize
from .verification import VerificationReport as VerificationReport
from .version import __version__ as __version__


def __getattr__(name: str) -> object:
    """``rl.compare_designs``, ``rl.isolate``, ``rl.RunSettings`` and ``rl.audit`` are
    imported on first use (they bring the simulator, python-flint), so that ``import
    retro_lmi`` stays light. ``rl.audit`` is :func:`retro_lmi.auditor.audit`, the
    independent re-check of a certificate file."""
    import importlib

    if name in ("audit", "AuditResult", "AuditInputError"):
        return getattr(importlib.import_module(".auditor", __name__), name)
    if name in ("compare_designs", "Comparison"):
        return getattr(importlib.import_module(".timedomain.compare", __name__), name)
    if name in ("isolate", "Isolation"):
        return getattr(importlib.import_module(".timedomain.isolation", __name__), name)
    if name == "RunSettings":
        return getattr(importlib.import_module(".timedomain.settings", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


__all__ = [
    "Assumption1Report", "AuditInputError", "AuditResult", "BadInputError", "Comparison",
    "DimensionError", "FormatError", "IllPosedError", "InaccurateSolutionWarning",
    "InfeasibleError", "InvalidOptionError",
    "Isolation", "Network", "NotDetectableError", "RetroLMIError", "RunSettings",
    "SamplingWarning", "SolverError", "SubNetwork",
    "Subsystem", "VerificationError", "VerificationReport", "api", "audit", "check",
    "check_assumption1", "check_brute_force", "check_exact", "cigre_lv_five",
    "compare_designs", "design", "discretize", "grid_from_pandapower", "isolate", "load_example",
    "lyapunov_certificate", "read_gains", "read_system", "report",
    "strongly_connected_subsets", "verify", "write_gains", "write_system",
]
