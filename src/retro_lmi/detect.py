"""The old import path of :mod:`retro_lmi.timedomain.detect` (named by the public API
since the first release): every public name of that package, re-exported."""

from __future__ import annotations

from .timedomain.detect import *  # noqa: F403
from .timedomain.detect import __all__ as __all__
