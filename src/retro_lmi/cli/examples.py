"""The ``retro-lmi examples`` command: the bundled example systems."""

from __future__ import annotations

import typer

from .. import io as rio
from .common import _errors


@_errors()
def examples_cmd() -> None:
    """List the bundled example systems."""
    for name in rio.example_names():
        net = rio.load_example(name)
        typer.echo(f"{name:18s} N={net.N:<3d} {net.name}")

