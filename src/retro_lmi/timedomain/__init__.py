"""The time domain: what happens to a network and its observer over time.

The files follow the flow of a run:

1. :mod:`~retro_lmi.timedomain.settings` - :class:`RunSettings`, every choice of a run
   (horizon, step, noise, false-alarm target, thresholds, events, policy), validated
   once against the network;
2. :mod:`~retro_lmi.timedomain.attacks` - the attack signals added to ``y``, ``x``, ``r``;
3. :mod:`~retro_lmi.timedomain.simulate` - the plant and the observer under attacks and
   disconnections (exact matrix exponentials, batched Monte Carlo noise);
4. :mod:`~retro_lmi.timedomain.detect` - the local tests on the residuals, their
   thresholds and the false-alarm calibration;
5. :mod:`~retro_lmi.timedomain.compare` - the designs side by side
   (:func:`compare_designs`, its result :mod:`~retro_lmi.timedomain.comparison`);
6. :mod:`~retro_lmi.timedomain.isolation` and :mod:`~retro_lmi.timedomain.separation` -
   alarm, disconnection and what the detection unit does after the cut.

``import retro_lmi.timedomain`` loads no solver. :func:`compare_designs` and
:func:`isolate` are also ``rl.compare_designs`` and ``rl.isolate``.
"""

from __future__ import annotations

from .settings import RunSettings as RunSettings

__all__ = ["RunSettings", "compare_designs", "isolate"]


def __getattr__(name: str) -> object:
    """``compare_designs`` and ``isolate`` (with their result classes) on first use."""
    if name in ("compare_designs", "Comparison"):
        from . import compare

        return getattr(compare, name)
    if name in ("isolate", "Isolation"):
        from . import isolation

        return getattr(isolation, name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
