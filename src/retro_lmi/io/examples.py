"""The bundled example systems (``retro_lmi/examples/*.json``)."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from ..exceptions import InvalidOptionError
from ..system import Network
from .system_format import read_system

__all__ = ["example_names", "example_path", "load_example"]


def example_names() -> list[str]:
    """Names of the bundled example systems.

    Examples
    --------
    >>> "path6" in example_names()
    True
    """
    root = resources.files("retro_lmi") / "examples"
    return sorted(p.name[:-5] for p in root.iterdir() if p.name.endswith(".json"))


def example_path(name: str) -> Path:
    """Filesystem path of a bundled example (``name`` without ``.json``)."""
    names = example_names()
    if name not in names:
        raise InvalidOptionError(f"unknown example {name!r}; bundled examples: "
                                 f"{', '.join(names)}")
    return Path(str(resources.files("retro_lmi") / "examples" / f"{name}.json"))


def load_example(name: str) -> Network:
    """Load a bundled example system by name (see :func:`example_names`).

    Examples
    --------
    >>> load_example("path6").N
    6
    """
    return read_system(example_path(name))

