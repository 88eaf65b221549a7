"""The version of retro_lmi in the source tree (``retro_lmi.__version__``).

A module of its own, importing nothing, so that a module of any layer (the report's
provenance, ``retro-lmi --version``) can read it without importing the package's
front end (``retro_lmi/__init__`` imports the API, which imports everything).
"""

from __future__ import annotations

__all__ = ["__version__"]

#: The version of this source tree (the installed distribution's metadata says the same
#: for an installed copy; ``pyproject.toml`` holds the one that is built).
__version__ = "0.1.0"
