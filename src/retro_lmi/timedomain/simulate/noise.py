"""Process and measurement noise of a run: its forms, their checks and the samples.

:meth:`~retro_lmi.timedomain.simulate.Simulator.run` takes ``noise={"y": spec, "x": spec}``:
measurement noise added to ``y`` and process noise added to ``x'``, white in discrete
time (one Gaussian sample per step, held over the step). ``spec`` is

* a number: the standard deviation of every channel (``l`` channels for ``"y"``, ``n``
  for ``"x"``);
* a mapping ``{id: entry}`` (subsystems left out are noiseless), each entry

  - a number: the standard deviation of each of the subsystem's channels;
  - a vector of ``l_i`` (``"y"``) or ``n_i`` (``"x"``) standard deviations;
  - an ``l_i x l_i`` / ``n_i x n_i`` covariance matrix: symmetric and positive
    *semi*definite (checked as the Kalman-Bucy design checks its covariances, with the
    tolerances of :mod:`retro_lmi.numerics`; a singular covariance is allowed).

**Samples.** For each signal, ``"y"`` first and then ``"x"``, the *active* channels are
those with a nonzero variance, in network order (subsystem by subsystem, channel by
channel). One array ``Z`` of standard normals of shape ``(steps, active)`` is drawn
from the run's ``numpy.random.default_rng(seed)``; the columns of a channel given by a
standard deviation (a number, a vector entry, or a covariance matrix without
off-diagonal entries) are ``Z[:, c] * sigma_c``; the columns of a subsystem with a full
covariance ``S`` are ``Z[:, cols] @ F.T`` with ``F`` the symmetric square root of ``S``
restricted to its active channels, from ``numpy.linalg.eigh`` (eigenvalues at
rounding level, :func:`~retro_lmi.numerics.singular_rtol`, set to 0), so that
``F F^T = S``. With standard deviations only (the
forms that existed before covariances), the samples are exactly those of
``rng.standard_normal((steps, active)) * sigma[active]``, bit for bit.

**Continuous-time intensities.** :func:`noise_from_intensities` converts the process
and sensor intensities of a ``retro-lmi/noise@1`` file (those the Kalman-Bucy design
reads) to the per-sample covariances of a run with step ``dt``: ``W / dt`` and
``V / dt``. White noise ``w`` of intensity ``W`` (``E w(t) w(s)^T = W delta(t - s)``)
integrated over a step ``h`` has covariance ``int_0^h int_0^h W delta(t - s) ds dt =
W h``; a sample ``w_k`` held over the step integrates to ``w_k h``, of covariance
``Cov(w_k) h^2``. They agree when ``Cov(w_k) = W / h``. Through the dynamics the exact
increment ``int_0^h e^{A s} W e^{A^T s} ds`` and the held one
``(int_0^h e^{A s} ds) (W / h) (int_0^h e^{A s} ds)^T`` both equal ``W h + O(h^2)``,
so the stationary covariances agree as ``h -> 0`` (for ``x' = a x + w``, the held
samples give ``W (1 - e^{a h}) / (a^2 h (1 + e^{a h}))``, against ``W / (2 |a|)``). For
the sensor, ``V / h`` is the covariance of continuous white noise of intensity ``V``
averaged over the step (the ideal anti-aliasing filter of a sampled measurement).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ...exceptions import InvalidOptionError
from ...numerics import singular_rtol
from ...observers.kalman import as_covariance, as_noise_matrix, resolve_noise_cov
from ...system import Network

__all__ = ["NoiseChannels", "NoiseModel", "is_noisy", "noise_from_intensities",
           "noise_stds", "parse_noise"]

FloatArray = NDArray[np.float64]
IntArray = NDArray[np.int64]

#: The signals noise is added to, in drawing order, and the size of each.
SIGNALS: tuple[tuple[str, str], ...] = (("y", "l"), ("x", "n"))
_WHAT = {"y": "measurement", "x": "process"}


@dataclass(frozen=True)
class NoiseChannels:
    """The noise of one signal (``y`` or ``x``) over the whole network.

    Attributes
    ----------
    active : array of int
        The channels with a nonzero variance, in network order: the columns drawn.
    sigma : array of float
        The standard deviation of each active channel given one (1 where a block of
        ``blocks`` decides).
    blocks : tuple of (array of int, array)
        ``(positions in active, F)``: those columns are ``Z[:, positions] @ F.T``.
    """

    active: IntArray
    sigma: FloatArray
    blocks: tuple[tuple[IntArray, FloatArray], ...] = field(default=())

    @property
    def largest_std(self) -> float:
        """The largest standard deviation of a channel (0 without noise)."""
        stds = self.sigma.copy()
        for pos, f in self.blocks:
            stds[pos] = np.sqrt(np.sum(f * f, axis=1))
        return float(np.max(stds, initial=0.0))

    def draw(self, rng: np.random.Generator, steps: int) -> FloatArray:
        """``steps x active`` samples (one standard-normal draw; see the module).

        Parameters
        ----------
        rng : numpy.random.Generator
        steps : int

        Returns
        -------
        array
        """
        z = rng.standard_normal((steps, self.active.size))
        out = z * self.sigma
        for pos, f in self.blocks:
            out[:, pos] = z[:, pos] @ f.T
        return out


@dataclass(frozen=True)
class NoiseModel:
    """The checked noise of a run: measurement (``y``) and process (``x``) channels."""

    y: NoiseChannels
    x: NoiseChannels

    def summary(self) -> dict[str, float]:
        """``{"y": largest std, "x": largest std}`` (what :func:`trajectory_size` needs)."""
        return {"y": self.y.largest_std, "x": self.x.largest_std}


def _sqrt_factor(cov: FloatArray) -> FloatArray:
    """The symmetric square root ``F`` of a PSD ``cov`` (``F F^T = cov``) from ``eigh``;
    eigenvalues below :func:`~retro_lmi.numerics.singular_rtol` times the largest are
    rounding and count as 0, so a singular covariance keeps its null space exactly."""
    w, U = np.linalg.eigh(cov)
    w = np.where(w > singular_rtol(w.size) * max(float(w[-1]), 0.0), w, 0.0)
    return (U * np.sqrt(w)) @ U.T


def _entry(value: Any, size: int, key: str, sid: str
           ) -> tuple[FloatArray, FloatArray | None]:
    """One subsystem's entry: ``(stds, None)`` or ``(variances, covariance)``."""
    try:
        a = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise InvalidOptionError(f"noise {key!r} of {sid!r}: expected a number, a vector of "
                                 "standard deviations or a covariance matrix") from None
    if a.ndim == 0:
        return np.full(size, float(a)), None
    if a.shape == (size,):
        return a, None
    if a.shape != (size, size):
        raise InvalidOptionError(
            f"noise {key!r} of {sid!r}: expected a number, {size} standard deviation(s) "
            f"or a {size} x {size} covariance, found shape {a.shape}")
    cov = as_covariance(a, size, f"{_WHAT[key]} noise covariance", f"noise of {sid!r}",
                        definite=False)
    if not np.any(cov - np.diag(np.diag(cov))):   # no correlation: standard deviations
        return np.sqrt(np.clip(np.diag(cov), 0.0, None)), None
    return np.diag(cov).copy(), cov


def _channels(network: Network, spec: Any, key: str, size: str) -> NoiseChannels:
    total = network.dims[size]
    sigma = np.zeros(total)
    covs: list[tuple[int, FloatArray]] = []
    if spec is None:
        pass
    elif isinstance(spec, Mapping):
        off = network.offsets[size]
        for sid, val in spec.items():
            if sid not in network.index:
                raise InvalidOptionError(f"noise for unknown subsystem id {sid!r}")
            k = network.index[sid]
            part, cov = _entry(val, off[k + 1] - off[k], key, sid)
            sigma[off[k]:off[k + 1]] = np.sqrt(np.clip(part, 0.0, None)) if cov is not None \
                else part
            if cov is not None:
                covs.append((off[k], cov))
    else:
        try:
            sigma[:] = float(spec)
        except (TypeError, ValueError):
            raise InvalidOptionError(f"noise {key!r}: expected a number or a mapping "
                                     "{id: standard deviation(s) or covariance}") from None
    if not (np.all(np.isfinite(sigma)) and np.all(sigma >= 0)):
        raise InvalidOptionError("noise standard deviations must be finite and >= 0")
    active = np.nonzero(sigma)[0]
    blocks = []
    for start, cov in covs:
        on = np.nonzero(np.diag(cov) > 0)[0]
        if on.size:
            sigma[start + on] = 1.0
            pos = np.searchsorted(active, start + on)
            blocks.append((pos.astype(np.int64), _sqrt_factor(cov[np.ix_(on, on)])))
    return NoiseChannels(active.astype(np.int64), sigma[active], tuple(blocks))


def parse_noise(network: Network, noise: Mapping[str, Any] | None) -> NoiseModel:
    """Check ``noise={"y": spec, "x": spec}`` against the network (forms: the module).

    Parameters
    ----------
    network : Network
    noise : mapping or None

    Returns
    -------
    NoiseModel

    Raises
    ------
    InvalidOptionError
        A key other than ``y`` and ``x``, an unknown subsystem id, a negative or
        non-finite standard deviation, an entry of the wrong shape, a covariance that
        is not symmetric or not positive semidefinite.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> net = radial_feeder(2)
    >>> m = parse_noise(net, {"y": 0.1, "x": {"s2": [[1.0, 0.5], [0.5, 1.0]]}})
    >>> m.y.active.tolist(), m.x.active.tolist()
    ([0, 1], [2, 3])
    >>> m.x.draw(np.random.default_rng(0), 3).shape
    (3, 2)
    """
    noise = dict(noise or {})
    unknown = set(noise) - {"y", "x"}
    if unknown:
        raise InvalidOptionError(f"noise keys {sorted(unknown)}: use 'y' and 'x'")
    y, x = (_channels(network, noise.get(key), key, size) for key, size in SIGNALS)
    return NoiseModel(y=y, x=x)


def noise_stds(noise: Mapping[str, Any]) -> list[float]:
    """Every standard deviation ``noise`` gives, without a network: the numbers, the
    vector entries and the square roots of the covariance diagonals.

    Examples
    --------
    >>> noise_stds({"y": 0.1, "x": {"s1": [[4.0, 0.0], [0.0, 0.0]]}})
    [0.1, 2.0, 0.0]
    """
    out: list[float] = []
    for spec in noise.values():
        if spec is None:
            continue
        for v in spec.values() if isinstance(spec, Mapping) else [spec]:
            try:
                a = np.asarray(v, dtype=float)
            except (TypeError, ValueError):
                raise InvalidOptionError(f"noise entry {v!r}: expected a number, a vector "
                                         "or a matrix of numbers") from None
            if a.ndim == 2 and a.shape[0] == a.shape[1]:
                a = np.sqrt(np.clip(np.diag(a), 0.0, None))
            out += [float(s) for s in np.ravel(a)]
    return out


def is_noisy(noise: Mapping[str, Any] | None) -> bool:
    """Some standard deviation (or covariance diagonal) of ``noise`` is > 0.

    Examples
    --------
    >>> is_noisy({"y": 0.0}), is_noisy({"x": {"s1": [[0.0, 0.0], [0.0, 1e-6]]}})
    (False, True)
    """
    return any(s > 0 for s in noise_stds(noise or {}))


def noise_from_intensities(network: Network, noise_cov: Mapping[str, Any], dt: float
                           ) -> dict[str, dict[str, list[list[float]]]]:
    """Per-sample covariances ``W_i / dt`` (on ``x``) and ``V_i / dt`` (on ``y``) from
    continuous-time intensities (derivation: the module docstring).

    Parameters
    ----------
    network : Network
    noise_cov : mapping
        The Kalman-Bucy covariances, as :func:`~retro_lmi.observers.kalman.read_noise_cov`
        reads a ``retro-lmi/noise@1`` file or as
        :func:`~retro_lmi.observers.kalman.resolve_noise_cov` takes them: per subsystem
        (or ``default``) ``{"process": W_i, "sensor": V_i[, "G": G_i]}``, intensities
        (spectral densities); a number is that multiple of the identity; with ``G_i``
        the process noise on ``x_i`` is ``G_i W_i G_i^T``. Both positive semidefinite.
    dt : float
        The run's step (s), > 0.

    Returns
    -------
    dict
        ``{"x": {id: W_i / dt}, "y": {id: V_i / dt}}``, matrices as nested lists (JSON),
        for ``Simulator.run(noise=...)``.

    Raises
    ------
    InvalidOptionError, DimensionError, FormatError
        As :func:`~retro_lmi.observers.kalman.resolve_noise_cov`; a covariance of the
        wrong shape, not symmetric or not positive semidefinite; ``dt`` not > 0.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> net = radial_feeder(2)
    >>> noise = noise_from_intensities(net, {"default": {"process": 0.02, "sensor": 0.001}},
    ...                                0.01)
    >>> noise["x"]["s1"], noise["y"]["s1"]
    ([[2.0, 0.0], [0.0, 2.0]], [[0.1]])
    """
    if not (isinstance(dt, int | float) and np.isfinite(dt) and dt > 0):
        raise InvalidOptionError(f"dt == {dt!r}, must be a finite number > 0")
    cov = resolve_noise_cov(network, noise_cov)
    out: dict[str, dict[str, list[list[float]]]] = {"x": {}, "y": {}}
    for s in network.subsystems:
        who = f"subsystem {s.id!r}"
        entry = cov[s.id]
        if entry.get("G") is None:
            w = as_covariance(entry["process"], s.n, "process noise intensity W", who,
                              definite=False)
        else:
            g = np.asarray(entry["G"], dtype=float)
            g = as_noise_matrix(g, (s.n, g.shape[1] if g.ndim == 2 else -1),
                                "process noise input G", who)
            wg = as_covariance(entry["process"], g.shape[1], "process noise intensity W",
                               who, definite=False)
            w = g @ wg @ g.T
            w = (w + w.T) / 2
        v = as_covariance(entry["sensor"], s.l, "sensor noise intensity V", who,
                          definite=False)
        out["x"][s.id] = (w / dt).tolist()
        out["y"][s.id] = (v / dt).tolist()
    return out
