"""Keep a split module's attribute assignments reaching the parts that use the names.

Before the split, ``monkeypatch.setattr(retro_lmi.observers.local, "solve", fake)``
replaced the ``solve`` that the local LMI solves called, because they lived in that
module. Now they live in a part (:mod:`retro_lmi.observers.local_lmi`), which binds
its own ``solve``. :func:`forward_assignments` makes the old module forward every
assignment to the parts that bind the same object under that name, so such patches
(and their undo) keep working; reading attributes is unchanged.
"""

from __future__ import annotations

import sys
import types
from collections.abc import Iterable

__all__ = ["ForwardingModule", "forward_assignments"]


class ForwardingModule(types.ModuleType):
    """A module whose attribute assignments also reach its parts (see the module notes).

    A part receives the assignment ``name = value`` when it binds ``name`` to the object
    this module bound to it before the assignment (the same import), so unrelated
    names that happen to be spelled alike are left alone.
    """

    def __setattr__(self, name: str, value: object) -> None:
        missing = object()
        current = self.__dict__.get(name, missing)
        if current is not missing:
            for part_name in self.__dict__.get("_forward_parts", ()):
                part = sys.modules.get(part_name)
                if part is not None and part.__dict__.get(name, missing) is current:
                    setattr(part, name, value)
        super().__setattr__(name, value)


def forward_assignments(module_name: str, parts: Iterable[str]) -> None:
    """Make the module ``module_name`` forward its attribute assignments to ``parts``.

    Parameters
    ----------
    module_name : str
        The module to convert (already in ``sys.modules``; call at its end).
    parts : iterable of str
        Full names of the modules it was split into.

    Examples
    --------
    >>> import retro_lmi.observers.local as local
    >>> import retro_lmi.observers.local_lmi as local_lmi
    >>> old = local.solve
    >>> local.solve = len
    >>> local_lmi.solve is len
    True
    >>> local.solve = old
    >>> local_lmi.solve is old
    True
    """
    module = sys.modules[module_name]
    module.__dict__["_forward_parts"] = tuple(parts)
    module.__class__ = ForwardingModule
