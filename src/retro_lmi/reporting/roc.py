"""The ROC section (only with a comparison that holds ROC curves): per design and
test, the delay and the detection probability at the threshold calibrated for the
false-alarm rate, the achieved rate with its 95 % interval, and the ROC figure
(:meth:`retro_lmi.timedomain.compare.Comparison.plot_roc`).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

from .text import finite_or_none

if TYPE_CHECKING:
    from ..timedomain.comparison import Comparison

__all__ = ["roc_section"]


def roc_section(comparison: Comparison | None) -> tuple[dict[str, Any] | None, bytes | None]:
    """The ROC section of a report.

    Parameters
    ----------
    comparison : Comparison or None
        From :func:`~retro_lmi.timedomain.compare.compare_designs` with ``far`` and ``roc=True``.

    Returns
    -------
    info : dict or None
        ``rows`` (one per design, attacked subsystem and test: ``design``,
        ``attacked``, ``test``, ``median_delay``, ``horizon``,
        ``detection_probability``, ``pd_ci``, ``false_alarms_per_hour``, ``far_ci``),
        ``far``, ``runs``, ``calibration_seconds``, ``noise``, ``attacked`` (the
        scenario of the figure); None when ``comparison`` holds no ROC curve.
    png : bytes or None
        The ROC figure.
    """
    rows = [rec for r in comparison.rows for rec in r.roc_records()] if comparison else []
    if comparison is None or not rows:
        return None, None
    from ..plotting import figure_png

    table = [{"design": rec["design"], "attacked": rec["attacked"], "test": rec["test"],
              "median_delay": finite_or_none(rec["median_delay"]),
              "horizon": rec["horizon"],
              "detection_probability": rec["detection_probability"],
              "pd_ci": list(rec["pd_ci"]),
              "false_alarms_per_hour": rec["false_alarms_per_hour"],
              "far_ci": list(rec["far_ci"])} for rec in rows]
    info = {"rows": table, "far": comparison.far, "runs": comparison.runs,
            "calibration_seconds": comparison.calibration_seconds,
            "noise": dict(comparison.noise), "attacked": rows[0]["attacked"]}
    return info, figure_png(comparison.plot_roc())
