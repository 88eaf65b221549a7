"""Modules that are also the public function of the same name.

``retro_lmi.verify`` is the module of the verification code and ``rl.verify(...)`` the
function of :mod:`retro_lmi.api`; likewise ``retro_lmi.report``. Making the module
callable keeps both: every ``from retro_lmi.verify import ...`` of today works, and
``rl.verify(network, gains)`` calls :func:`retro_lmi.api.verify`.
"""

from __future__ import annotations

import importlib
import sys
import types
from typing import Any

__all__ = ["make_callable"]


class _CallableModule(types.ModuleType):
    """A module whose call is the API function named in ``__api_function__``."""

    __api_function__: str

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        api = importlib.import_module("retro_lmi.api")
        return getattr(api, self.__api_function__)(*args, **kwargs)


def make_callable(module_name: str, function: str) -> None:
    """Make module ``module_name`` callable as ``retro_lmi.api.<function>``."""
    module = sys.modules[module_name]
    module.__class__ = _CallableModule
    module.__api_function__ = function  # type: ignore[attr-defined]
