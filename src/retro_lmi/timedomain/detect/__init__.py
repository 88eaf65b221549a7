"""Decision tests on the local residuals, their thresholds, and detection metrics.

Tests (each local: subsystem ``i`` uses its own residual ``eps_i`` only):

* :class:`NormalizedThreshold` — the paper's rule: alarm when
  ``||eps_i(t)|| / ||gamma_i|| > threshold``, with ``gamma_i`` the DC gain from the
  attack to ``eps_i`` computed from the realisation (:func:`residual_dc_gain`);
* :class:`WindowChi2` — ``sum over the last `window` samples of
  eps_i^T Sigma_i^{-1} eps_i`` (``Sigma_i`` the noise-only residual covariance);
* :class:`Cusum` — ``g_k = max(0, g_{k-1} + |eps_i| / sigma_i - drift)``.

Thresholds for a target false-alarm rate are found by Monte Carlo on a stationary
noise-only run (:func:`stationary_noise_residuals`: independent chains, each after a
burn-in of ten time constants of the slowest error mode), by default long enough for
20 false alarms at the target (:func:`default_calibration_seconds`): the threshold is
the smallest one whose number of up-crossings per hour in the calibration run does not
exceed the target (:func:`calibrate_threshold`). The rate at that threshold is then
measured out of sample on an independent run of the same length, with a 95 % interval
(:func:`calibrate_far`, :class:`FarCalibration`). A false alarm is an up-crossing of
the threshold when no attack is present.

Detection semantics (:func:`detections`), for an attack starting at ``t_a``; the
*onset* of residual ``i`` is its first sample that the attack can influence
(:func:`attack_onset`: ``t_a`` itself when the attack reaches ``eps_i`` directly, as
a measurement attack does, else the next sample, since the states are continuous):

* an alarm is an up-crossing of the threshold by a test's statistic; alarms before
  the onset are **false alarms** (the attack cannot have caused them), counted per
  subsystem with the time of the first;
* a test whose statistic is above the threshold at the last sample before the onset
  is **already in alarm at the attack start**: it gets no detection time and the
  detection delay is undefined (``nan``; ``null`` in JSON), never 0;
* otherwise the **detection time** is the first alarm at or after the onset,
  interpolated linearly between the two samples around the crossing; ``nan`` when
  there is none ("no alarm"). The detection delay is the attacked subsystem's
  detection time minus ``t_a``.

Modules: :mod:`~retro_lmi.timedomain.detect.gain` (residual slices, ``gamma_i``),
:mod:`~retro_lmi.timedomain.detect.detectors` (the tests),
:mod:`~retro_lmi.timedomain.detect.crossings`,
:mod:`~retro_lmi.timedomain.detect.detections` (the semantics above),
:mod:`~retro_lmi.timedomain.detect.calibration` (thresholds at a false-alarm rate),
:mod:`~retro_lmi.timedomain.detect.roc` (ROC curves: detection probability within a horizon
against false alarms per hour, with confidence intervals).
"""

from __future__ import annotations

from .calibration import (
    DelayAtFalseAlarmRate,
    FarCalibration,
    FirstAlarmsAtFalseAlarmRate,
    MonteCarloRuns,
    NoiseRun,
    PerTestThreshold,
    calibrate_far,
    calibrate_threshold,
    default_calibration_seconds,
    delay_at_false_alarm_rate,
    false_alarms_per_hour,
    first_alarms_at_false_alarm_rate,
    monte_carlo_runs,
    noise_only_residuals,
    noise_runs,
    rate_interval,
    stationary_noise_residuals,
)
from .crossings import first_crossing
from .detections import (
    ALREADY_IN_ALARM,
    DETECTED,
    NO_ALARM,
    LocalDetection,
    attack_onset,
    detection_times,
    detections,
    detections_of,
    peak_deviation,
)
from .detectors import (
    TESTS,
    Cusum,
    Detector,
    NormalizedThreshold,
    TestKind,
    WindowChi2,
    make_detector,
)
from .gain import GAMMA_MODES, GammaMode, residual_dc_gain, residual_slices
from .roc import RocCurve, RocPoint, roc_curve

__all__ = [
    "ALREADY_IN_ALARM",
    "DETECTED",
    "NO_ALARM",
    "TESTS",
    "Cusum",
    "DelayAtFalseAlarmRate",
    "Detector",
    "FarCalibration",
    "NoiseRun",
    "LocalDetection",
    "MonteCarloRuns",
    "NormalizedThreshold",
    "RocCurve",
    "RocPoint",
    "TestKind",
    "WindowChi2",
    "attack_onset",
    "calibrate_far",
    "calibrate_threshold",
    "default_calibration_seconds",
    "delay_at_false_alarm_rate",
    "detection_times",
    "detections",
    "detections_of",
    "false_alarms_per_hour",
    "first_crossing",
    "make_detector",
    "monte_carlo_runs",
    "first_alarms_at_false_alarm_rate",
    "FirstAlarmsAtFalseAlarmRate",
    "PerTestThreshold",
    "noise_only_residuals",
    "noise_runs",
    "rate_interval",
    "stationary_noise_residuals",
    "peak_deviation",
    "GAMMA_MODES",
    "GammaMode",
    "residual_dc_gain",
    "residual_slices",
    "roc_curve",
]
