"""The local tests: a statistic per subsystem from its own residual, and a threshold.

:class:`NormalizedThreshold` (the paper's rule), :class:`WindowChi2`, :class:`Cusum`,
and :func:`make_detector` to build one by name.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, Literal, Protocol, get_args

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import InvalidOptionError
from ..attacks import Attack
from ..simulate import Simulator
from .gain import residual_dc_gain, residual_slices

__all__ = ["TESTS", "Cusum", "Detector", "NormalizedThreshold", "TestKind", "WindowChi2",
           "make_detector"]

FloatArray = NDArray[np.float64]
#: The local tests :func:`make_detector` builds.
TestKind = Literal["normalized", "chi2", "cusum"]
#: The values of :data:`TestKind`.
TESTS: tuple[TestKind, ...] = get_args(TestKind)


class Detector(Protocol):
    """A local test: a statistic per subsystem and a threshold."""

    threshold: float
    slices: Mapping[str, slice]

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """Statistic series ``(K, N)`` from a residual series ``(K, l)``."""

    def online(self, dt: float) -> Any:
        """A callable ``(t, eps) -> ids whose alarm fires`` for closed-loop runs."""


def _norms(residual: FloatArray, slices: Mapping[str, slice]) -> FloatArray:
    return np.stack([np.linalg.norm(residual[..., sl], axis=-1) for sl in slices.values()],
                    axis=-1)


@dataclass
class NormalizedThreshold:
    """The paper's decision rule ``||eps_i|| / ||gamma_i|| > threshold``.

    Parameters
    ----------
    slices : mapping
        ``{id: slice}`` of the stacked residual (:func:`residual_slices`).
    gamma : mapping
        ``{id: gamma_i}``; an entry with ``||gamma_i|| = 0`` gives a statistic of 0
        (that residual cannot see the attack).
    threshold : float
    scale : float
        Multiplies the statistic (the paper's ``|a_bar|`` for ``|a| eps / gamma``).
    """

    slices: Mapping[str, slice]
    gamma: Mapping[str, ArrayLike]
    threshold: float = 0.95
    scale: float = 1.0

    def _den(self) -> FloatArray:
        return np.array([float(np.linalg.norm(np.asarray(self.gamma[k], dtype=float)))
                         for k in self.slices])

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """``scale * ||eps_i|| / ||gamma_i||`` per sample and subsystem."""
        den = self._den()
        with np.errstate(divide="ignore", invalid="ignore"):
            out = self.scale * _norms(residual, self.slices) / den
        return np.where(den > 0, out, 0.0)

    def online(self, dt: float) -> Any:
        """Closed-loop callable."""
        ids = list(self.slices)
        den = self._den()

        def step(t: float, eps: FloatArray) -> list[str]:
            s = self.scale * _norms(eps, self.slices)
            return [ids[k] for k in range(len(ids)) if den[k] > 0
                    and s[k] / den[k] > self.threshold]

        return step


@dataclass
class WindowChi2:
    """Windowed chi-squared test ``sum_{last window} eps_i^T Sigma_i^{-1} eps_i``.

    Parameters
    ----------
    slices : mapping
    covariance : mapping
        ``{id: Sigma_i}`` (``l_i x l_i``; a number means ``sigma^2 I``): the noise-only
        residual covariance (see :func:`noise_only_residuals`).
    window : int
        Samples in the window.
    threshold : float
    """

    slices: Mapping[str, slice]
    covariance: Mapping[str, ArrayLike]
    window: int = 20
    threshold: float = 1.0

    def __post_init__(self) -> None:
        if self.window < 1:
            raise InvalidOptionError(f"window == {self.window}, must be >= 1")

    def _whiten(self, residual: FloatArray) -> FloatArray:
        cols = []
        for sid, sl in self.slices.items():
            e = residual[..., sl]
            S = np.atleast_2d(np.asarray(self.covariance[sid], dtype=float))
            if S.shape == (1, 1) and e.shape[-1] > 1:
                S = S[0, 0] * np.eye(e.shape[-1])
            Si = np.linalg.inv(S)
            cols.append(np.einsum("...i,ij,...j->...", e, Si, e))
        return np.stack(cols, axis=-1)

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """Windowed sum of the whitened squared residual."""
        q = self._whiten(residual)
        c = np.cumsum(q, axis=-2)
        out = c.copy()
        w = self.window
        out[..., w:, :] = c[..., w:, :] - c[..., :-w, :]
        return out

    def online(self, dt: float) -> Any:
        """Closed-loop callable."""
        ids = list(self.slices)
        buf: list[FloatArray] = []

        def step(t: float, eps: FloatArray) -> list[str]:
            buf.append(self._whiten(eps[None, :])[0])
            if len(buf) > self.window:
                buf.pop(0)
            s = np.sum(buf, axis=0)
            return [ids[k] for k in range(len(ids)) if s[k] > self.threshold]

        return step


@dataclass
class Cusum:
    """One-sided CUSUM on ``|eps_i| / sigma_i``: ``g = max(0, g + s - drift)``.

    Parameters
    ----------
    slices : mapping
    sigma : mapping
        ``{id: sigma_i}`` noise-only residual standard deviation (of the norm's
        components).
    drift : float or mapping
        Subtracted per sample (``> E[s]`` under no attack keeps ``g`` near 0): one
        number for every test, or ``{id: drift_i}``.
    threshold : float
    """

    slices: Mapping[str, slice]
    sigma: Mapping[str, float]
    drift: float | Mapping[str, float] = 1.5
    threshold: float = 10.0

    def _drifts(self) -> FloatArray:
        if isinstance(self.drift, Mapping):
            return np.array([float(self.drift[k]) for k in self.slices])
        return np.full(len(self.slices), float(self.drift))

    def statistic(self, residual: FloatArray, dt: float) -> FloatArray:
        """CUSUM series per subsystem (restarting from 0 at the first sample)."""
        sig = np.array([float(self.sigma[k]) for k in self.slices])
        s = _norms(residual, self.slices) / sig
        d = self._drifts()
        g = np.zeros_like(s)
        acc = np.zeros(s.shape[:-2] + s.shape[-1:])
        for k in range(s.shape[-2]):
            acc = np.maximum(0.0, acc + s[..., k, :] - d)
            g[..., k, :] = acc
        return g

    def online(self, dt: float) -> Any:
        """Closed-loop callable."""
        ids = list(self.slices)
        sig = np.array([float(self.sigma[k]) for k in self.slices])
        d = self._drifts()
        acc = np.zeros(len(ids))

        def step(t: float, eps: FloatArray) -> list[str]:
            nonlocal acc
            acc = np.maximum(0.0, acc + _norms(eps, self.slices) / sig - d)
            return [ids[k] for k in range(len(ids)) if acc[k] > self.threshold]

        return step


def make_detector(test: TestKind, sim: Simulator, *, attack: Attack | None = None,
                  noise_residual: FloatArray | None = None, threshold: float = 0.95,
                  window: int = 20, drift: float | None = None,
                  only: str | None = None) -> Detector:
    """Build a test by name: ``normalized`` (needs ``attack`` for ``gamma``), ``chi2`` or
    ``cusum`` (need ``noise_residual``, a noise-only residual series, for the noise
    statistics).

    With ``only`` (a subsystem id), the test of that subsystem alone, on residual
    series that hold only its columns (``residual[..., residual_slices(net)[only]]``,
    ``noise_residual`` included): what a Monte Carlo of one local test needs to keep.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> sim = Simulator(radial_feeder(2), design="zero")
    >>> make_detector("normalized", sim, attack=parse_attack("s1:r[0]:step:1@0")).threshold
    0.95
    """
    slices = residual_slices(sim.network)
    if only is not None:
        if only not in slices:
            raise InvalidOptionError(f"only {only!r}: not a subsystem of the network")
        sl = slices[only]
        slices = {only: slice(0, sl.stop - sl.start)}
    if test == "normalized":
        if attack is None:
            raise InvalidOptionError("the normalized test needs the attack (for gamma)")
        gamma = residual_dc_gain(sim, attack)
        return NormalizedThreshold(slices, {k: gamma[k] for k in slices}, threshold)
    if noise_residual is None:
        raise InvalidOptionError(f"the {test} test needs a noise-only residual series")
    flat = noise_residual.reshape(-1, noise_residual.shape[-1])
    if test == "chi2":
        cov = {sid: np.atleast_2d(np.cov(flat[:, sl], rowvar=False)) for sid, sl in
               slices.items()}
        return WindowChi2(slices, cov, window=window, threshold=threshold)
    if test == "cusum":
        sig = {sid: float(np.sqrt(np.mean(np.sum(flat[:, sl] ** 2, axis=1)))) for sid, sl in
               slices.items()}
        # each local test's own drift: the 90 % quantile of its normalised norm
        norms = _norms(flat, slices) / np.array(list(sig.values()))
        d: float | dict[str, float] = (
            {sid: float(np.quantile(norms[:, k], 0.9)) for k, sid in enumerate(slices)}
            if drift is None else drift)
        return Cusum(slices, sig, drift=d, threshold=threshold)
    raise InvalidOptionError(f"test {test!r}: use normalized, chi2 or cusum")
