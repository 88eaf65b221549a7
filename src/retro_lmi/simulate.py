"""Time-domain simulation of a plant and its distributed observer under attacks and
disconnections.

Model
-----
The plant is eq. 1 with additive attacks (see :mod:`retro_lmi.attacks`); the observer
is eq. 2 (``design`` ``zero``, ``conventional``, ``naive`` or ``eq2``: gains ``H_i``,
``zero`` forces ``H_i = 0``) or the retrofit observer eq. 6 (``design="retrofit"``),
realised by :func:`retro_lmi.observers.realize.observer`. The observer receives the
(possibly attacked, possibly noisy) measurements ``y`` and the *true* reference ``r``.
The residual is ``eps = y - y_hat``.

Topology and disconnection
--------------------------
The topology is the set of connected subsystems. Disconnecting ``Sigma_j`` cuts all
its couplings, both ways: ``w_j`` (and ``w_hat_j``) no longer reach the others, and
``v_j`` no longer receives theirs. The disconnected subsystem is **not** dropped: it
keeps running as an island (``x_j' = A_j x_j + B_j r_j + ...``), with its own local
observer, so that its residual stays available and reconnection (restoration) resumes
from its current state. States are continuous across events.

Discretisation
--------------
Between events the joint plant + observer system is LTI; it is discretised exactly
for inputs held constant over a step (zero-order hold, matrix exponential of the
augmented matrix ``[[F, G], [0, 0]] h``), with the matrices cached per topology and
step length, so that long runs cost one matrix-vector product per step. The time grid
is uniform (``dt``) with every event time and every attack breakpoint inserted, so
steps, pulses and disconnections are exact; waveforms that vary within a step (ramp,
sine, noise) are sampled at the step start.

Noise
-----
``noise={"y": sigma_y, "x": sigma_x}``: independent Gaussian samples per step, held
over the step, from ``numpy.random.default_rng(seed)``; ``sigma`` is a number or a
mapping ``{id: number}``.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import scipy.linalg as sla
from numpy.typing import ArrayLike, NDArray

from .attacks import TIME_TOL, Attack, attack_columns, validate_attacks
from .exceptions import InvalidOptionError
from .io import check_gains, write_atomic
from .observers.realize import observer
from .system import Network

__all__ = [
    "MAX_TRAJECTORY_BYTES",
    "Event",
    "SimulationResult",
    "Simulator",
    "TrajectorySize",
    "disconnect",
    "reconnect",
    "set_reference",
    "simulate",
    "trajectory_size",
]

FloatArray = NDArray[np.float64]
#: Entries of the discretised matrices below this fraction of the largest are dropped.
DROP_TOL = 1e-17
#: exp(F h) is stepped as a sparse matrix when its density is below this.
SPARSE_DENSITY = 0.3
#: A run refuses to start when its stored trajectories (and the per-step arrays held
#: with them) would need more memory than this (bytes; see
#: :meth:`Simulator.trajectory_size`). Read at each run, so it can be changed.
MAX_TRAJECTORY_BYTES = 2 * 1024**3
#: The smallest step (s): event and attack times are matched to ``TIME_TOL`` (1e-9 s),
#: so a step must be much longer than that.
MIN_DT = 1e-7   # 100 TIME_TOL
#: Rows per block when per-step arrays are formed from the stored states (bounds the
#: temporaries of a long run to a few MB).
ROW_BLOCK = 8192
OBSERVER_KIND = {"retrofit": "retrofit", "zero": "eq2", "conventional": "eq2",
                 "naive": "eq2", "eq2": "eq2"}


@dataclass(frozen=True)
class Event:
    """A change at time ``time``: ``disconnect`` / ``reconnect`` subsystems, or set a
    ``reference`` (``{id: values}``)."""

    time: float
    kind: str
    subsystems: tuple[str, ...] = ()
    reference: Mapping[str, tuple[float, ...]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in ("disconnect", "reconnect", "reference"):
            raise InvalidOptionError(f"event kind {self.kind!r}: use disconnect, reconnect or "
                                      "reference")
        if not (isinstance(self.time, int | float) and math.isfinite(self.time)):
            raise InvalidOptionError(
                f"{self.kind} event: time {self.time!r} must be a finite number")
        if self.time < 0:
            raise InvalidOptionError(f"{self.kind} event at t = {self.time:g}: negative time")


def disconnect(subsystems: Iterable[str], at: float) -> Event:
    """Disconnect subsystems at time ``at``.

    Examples
    --------
    >>> disconnect(["s3", "s4"], at=5.0).subsystems
    ('s3', 's4')
    """
    return Event(float(at), "disconnect", tuple(subsystems))


def reconnect(subsystems: Iterable[str], at: float) -> Event:
    """Reconnect (restore) subsystems at time ``at``."""
    return Event(float(at), "reconnect", tuple(subsystems))


def set_reference(values: Mapping[str, ArrayLike], at: float) -> Event:
    """Change the references of some subsystems at time ``at`` (``{id: r_i}``)."""
    ref = {k: tuple(float(x) for x in np.atleast_1d(np.asarray(v, dtype=float)))
           for k, v in values.items()}
    return Event(float(at), "reference", reference=ref)


@dataclass
class SimulationResult:
    """Trajectories of one simulation (rows are times).

    Attributes
    ----------
    t : ndarray (K,)
    x, x_hat : ndarray (K, n)
        Plant and observer states (stacked in network order).
    chi : ndarray (K, n) or None
        Retrofit compensator states (``design="retrofit"``).
    y, y_hat, residual : ndarray (K, l)
        Measurements (attacked and noisy, as the observer sees them), estimates and
        ``residual = y - y_hat``.
    w, w_hat : ndarray (K, q)
    topology : list of (float, tuple of str)
        From each change on: the connected subsystems.
    alarms : dict
        ``{id: first alarm time}`` in closed-loop mode.
    ids, design, signal_names
        Bookkeeping (names of the columns of ``y``, ``x``, ...).
    """

    t: FloatArray
    x: FloatArray
    x_hat: FloatArray
    chi: FloatArray | None
    y: FloatArray
    y_hat: FloatArray
    residual: FloatArray
    w: FloatArray
    w_hat: FloatArray
    topology: list[tuple[float, tuple[str, ...]]]
    alarms: dict[str, float]
    ids: tuple[str, ...]
    design: str
    signal_names: dict[str, list[str]]
    attacks: list[Attack] = field(default_factory=list)

    def residual_of(self, subsystem: str) -> FloatArray:
        """Columns of ``residual`` that belong to one subsystem (``(K, l_i)``)."""
        cols = [k for k, nm in enumerate(self.signal_names["y"])
                if nm.split("[")[1].rstrip("]") == subsystem]
        return self.residual[:, cols]

    def output_of(self, subsystem: str) -> FloatArray:
        """Columns of ``y`` that belong to one subsystem."""
        cols = [k for k, nm in enumerate(self.signal_names["y"])
                if nm.split("[")[1].rstrip("]") == subsystem]
        return self.y[:, cols]

    def arrays(self) -> dict[str, FloatArray]:
        """All trajectories as a dict of arrays (what NPZ export writes)."""
        out = {"t": self.t, "x": self.x, "x_hat": self.x_hat, "y": self.y,
               "y_hat": self.y_hat, "residual": self.residual, "w": self.w,
               "w_hat": self.w_hat}
        if self.chi is not None:
            out["chi"] = self.chi
        return out

    def to_npz(self, path: str | os.PathLike[str]) -> Path:
        """Write all trajectories and the topology to an ``.npz`` file (atomically).

        The folder must exist (it is not created: a missing folder is most often a
        mistyped path); an existing file is replaced only once the new one is complete.

        Raises
        ------
        OSError
            The folder is missing or the file cannot be written; the message names
            ``path``, never the temporary file.
        """
        data: dict[str, Any] = dict(self.arrays())
        data["ids"] = np.array(self.ids)
        data["topology_times"] = np.array([t for t, _ in self.topology])
        data["topology_connected"] = np.array([",".join(c) for _, c in self.topology])
        data["alarm_ids"] = np.array(list(self.alarms))
        data["alarm_times"] = np.array(list(self.alarms.values()), dtype=float)
        for k, v in self.signal_names.items():
            data[f"names_{k}"] = np.array(v)
        # the temporary name ends in .npz, else numpy appends it
        return _write_atomic(path, ".npz", lambda tmp: np.savez_compressed(tmp, **data))

    def _columns(self) -> tuple[list[str], FloatArray]:
        names = ["t"]
        cols = [self.t[:, None]]
        for key, arr in (("y", self.y), ("y_hat", self.y_hat), ("residual", self.residual),
                         ("x", self.x), ("x_hat", self.x_hat)):
            base = self.signal_names["y" if key in ("y", "y_hat", "residual") else "x"]
            names += [nm.replace("y[", f"{key}[", 1).replace("x[", f"{key}[", 1)
                      for nm in base]
            cols.append(arr)
        return names, np.hstack(cols)

    def to_csv(self, path: str | os.PathLike[str]) -> Path:
        """Write time, y, y_hat, residual, x, x_hat as CSV columns (atomically; the
        folder must exist, as for :meth:`to_npz`)."""
        names, data = self._columns()
        return _write_atomic(path, ".csv", lambda tmp: np.savetxt(
            tmp, data, delimiter=",", header=",".join(names), comments=""))

    def to_dataframe(self) -> Any:
        """The CSV columns as a pandas DataFrame (needs pandas)."""
        try:
            import pandas as pd
        except ImportError:  # pragma: no cover - depends on the environment
            raise ImportError("to_dataframe needs pandas (pip install pandas)") from None
        names, data = self._columns()
        return pd.DataFrame(data, columns=names)


# ------------------------------------------------------------------------- files
def _write_atomic(path: str | os.PathLike[str], suffix: str,
                  write: Callable[[str], Any]) -> Path:
    """:func:`retro_lmi.io.write_atomic` (errors name ``path``; nothing half-written)."""
    return write_atomic(path, write, suffix=suffix)


# ------------------------------------------------------------------------- simulator
def _topology_network(network: Network, connected: frozenset[str]) -> Network:
    cpl = {k: v for k, v in network.couplings.items() if k[0] in connected and k[1] in
           connected}
    return Network(network.subsystems, cpl, name=network.name)


def _merge_times(grid: FloatArray, extra: Sequence[float], t_end: float) -> FloatArray:
    """The grid with the breakpoints inserted and sorted.

    A breakpoint within ``TIME_TOL`` of an earlier kept breakpoint is dropped, and a
    grid point within ``TIME_TOL`` of a breakpoint is replaced by the breakpoint's
    exact value (so that steps start exactly); times beyond ``t_end`` are dropped.
    Vectorised over the grid (the breakpoints are few; the grid may be long).
    """
    kept: list[float] = []
    for x in sorted(float(v) for v in extra):
        if not kept or x - kept[-1] > TIME_TOL:
            kept.append(x)
    bps = np.asarray(kept, dtype=float)
    if bps.size:
        j = np.searchsorted(bps, grid)
        below = np.clip(j - 1, 0, bps.size - 1)
        above = np.clip(j, 0, bps.size - 1)
        near = (np.abs(grid - bps[below]) <= TIME_TOL) | (np.abs(bps[above] - grid)
                                                          <= TIME_TOL)
        grid = np.sort(np.concatenate([grid[~near], bps]))
    return grid[grid <= t_end + 1e-12]


def _stepper(Phi: FloatArray) -> Any:
    """``Phi`` as a CSR matrix when it is sparse enough to step faster that way."""
    if Phi.shape[0] >= 64 and np.count_nonzero(Phi) < SPARSE_DENSITY * Phi.size:
        import scipy.sparse as sp

        return sp.csr_matrix(Phi)
    return Phi


def _flush_subnormal(z: FloatArray) -> None:
    """Set entries below 1e-280 in magnitude to zero (subnormals are slow)."""
    z[np.abs(z) < 1e-280] = 0.0


def _names(network: Network, size: str, prefix: str) -> list[str]:
    out = []
    for s in network.subsystems:
        out += [f"{prefix}[{s.id}][{j}]" for j in range(getattr(s, size))]
    return out


@dataclass(frozen=True)
class TrajectorySize:
    """Memory a run needs: ``steps`` time samples of ``width`` 8-byte values each.

    ``width`` counts what is held per time sample: the time, the joint plant +
    observer state, the input columns used, the measured / estimated / residual and
    interconnection signals, and the per-sample work arrays (the noise draws, the
    topology index, step lengths, attack waveforms). Arrays of a fixed size (the
    discretised matrices) are not counted.
    """

    steps: int
    width: int
    #: Bytes that do not grow with the run: the row blocks the per-sample arrays are
    #: formed in, and the matrix exponential of one discretisation.
    fixed: int = 0

    @property
    def nbytes(self) -> int:
        """``steps * width * 8 + fixed``."""
        return self.steps * self.width * 8 + self.fixed

    @staticmethod
    def gib(nbytes: float) -> str:
        """``nbytes`` in GiB for a message, e.g. ``"74.5 GiB"``, ``"2,682 GiB"``."""
        g = nbytes / 1024**3
        return f"{g:,.0f} GiB" if g >= 100 else f"{g:.3g} GiB"


def trajectory_size(network: Network, t_end: float, dt: float, *, design: str = "retrofit",
                    attacks: Sequence[Attack] = (), noise: Mapping[str, Any] | None = None,
                    events: Sequence[Event] = ()) -> TrajectorySize:
    """Upper bound on the memory of one :meth:`Simulator.run` (before it allocates).

    Parameters
    ----------
    network : Network
    t_end, dt : float
        Horizon and step (s).
    design : str
        The observer (``retrofit`` has twice the observer states).
    attacks, noise, events
        As for :meth:`Simulator.run` (each attack and each noisy signal adds an input
        column; breakpoints add time samples).

    Returns
    -------
    TrajectorySize

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> size = trajectory_size(radial_feeder(6), 10.0, 1e-9)
    >>> size.steps, TrajectorySize.gib(size.nbytes)
    (10000000002, '6,035 GiB')
    """
    d = network.dims
    n, l_, q, m = d["n"], d["l"], d["q"], d["m"]
    no = n * (2 if OBSERVER_KIND.get(design) == "retrofit" else 1)
    steps = int(math.floor(t_end / dt + 1e-9)) + 2
    steps += len(events) + sum(len(a.breakpoints()) for a in attacks)
    noise = noise or {}
    noisy = sum(size for key, size in (("y", l_), ("x", n)) if noise.get(key))
    # time; joint state; input columns; the noise draw and its scaled copy; y, y_hat,
    # residual, w, w_hat; work arrays of one value per sample (topology index, step
    # lengths and their rounding, an attack waveform and its masks, row indices)
    nu = m + len(attacks) + noisy
    width = 1 + (n + no) + nu + 2 * noisy + 3 * l_ + 2 * q + 8
    block = min(ROW_BLOCK, steps) * (2 * (n + no) + nu + 2 * max(l_, q))
    fixed = 8 * (block + 8 * (n + no + nu) ** 2)
    return TrajectorySize(steps, width, fixed)


@dataclass
class _Topo:
    """Continuous-time joint matrices of one topology."""

    F: FloatArray
    G: FloatArray
    Cz: dict[str, FloatArray]
    Du: dict[str, FloatArray]


class Simulator:
    """Plant plus distributed observer, with cached discretisations per topology.

    Parameters
    ----------
    network : Network
    gains : mapping, optional
        ``{id: H_i}``; required unless ``design="zero"``.
    design : {"retrofit", "conventional", "naive", "zero", "eq2"}
        ``retrofit`` uses eq. 6; the others eq. 2 (``zero`` with ``H_i = 0``).
    dt : float
        Nominal step (s).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.observers.designs import retrofit_design
    >>> net = radial_feeder(3)
    >>> sim = Simulator(net, retrofit_design(net).gains, dt=0.01)
    >>> res = sim.run(1.0, x0=np.ones(6))
    >>> res.residual.shape
    (101, 3)
    """

    def __init__(self, network: Network, gains: Mapping[str, ArrayLike] | None = None, *,
                 design: str = "retrofit", dt: float = 0.01) -> None:
        if design not in OBSERVER_KIND:
            raise InvalidOptionError(f"design {design!r}: use {', '.join(OBSERVER_KIND)}")
        if not (isinstance(dt, int | float) and math.isfinite(dt) and dt > 0):
            raise InvalidOptionError(f"dt == {dt!r}, must be a finite number > 0")
        if dt < MIN_DT:
            raise InvalidOptionError(f"dt == {dt!r} is below {MIN_DT:g} s, the smallest "
                                     f"step (times are matched to {TIME_TOL:g} s)")
        if design == "zero" or gains is None:
            if design != "zero":
                raise InvalidOptionError(f"design {design!r} needs gains")
            gains = {s.id: np.zeros((s.n, s.l)) for s in network.subsystems}
        check_gains(network, gains)
        self.network = network
        self.gains = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
        self.design = design
        self.kind = OBSERVER_KIND[design]
        self.dt = float(dt)
        self._topos: dict[frozenset[str], _Topo] = {}
        self._disc: dict[tuple[frozenset[str], float, tuple[int, ...]],
                         tuple[FloatArray, FloatArray]] = {}
        d = network.dims
        self.n, self.l, self.q, self.m = d["n"], d["l"], d["q"], d["m"]
        self.no = self.n * (2 if self.kind == "retrofit" else 1)

    # -- continuous-time matrices -------------------------------------------------
    def _topology(self, connected: frozenset[str]) -> _Topo:
        topo = self._topos.get(connected)
        if topo is not None:
            return topo
        net = _topology_network(self.network, connected)
        sub = net.subnetwork()
        Acl, Bcl, Ccl, Dcl = sub.A_cl, sub.B_cl, sub.C_cl, sub.D_cl
        Gx, Gr = sub.w_map
        phi_inv = np.linalg.inv(sub.phi) if sub.phi.size else np.zeros((0, 0))
        Lw = sub.L @ sub.M @ phi_inv          # a_w -> x'
        Ew = sub.E @ sub.M @ phi_inv          # a_w -> y
        obs = observer(net, self.gains, kind=self.kind)  # type: ignore[arg-type]
        Ao, Bo, Co, Do = obs.A, obs.B, obs.C, obs.D
        Boy, Bor = Bo[:, :self.l], Bo[:, self.l:]
        Doy, Dor = Do[:, :self.l], Do[:, self.l:]
        n, no, l_, q, m = self.n, self.no, self.l, self.q, self.m
        # inputs u = [r (m), a_r (m), a_x (n), a_w (q), a_y (l), noise_y (l), noise_x (n)]
        Ir, In, Il = np.eye(m), np.eye(n), np.eye(l_)
        Zn = np.zeros
        Gp = np.hstack([Bcl, Bcl @ Ir, In, Lw, Zn((n, l_)), Zn((n, l_)), In])
        Yu = np.hstack([Dcl, Dcl, Zn((l_, n)), Ew, Il, Il, Zn((l_, n))])  # y = Ccl x + Yu u
        Go = Boy @ Yu
        Go[:, :m] += Bor
        F = np.block([[Acl, Zn((n, no))], [Boy @ Ccl, Ao]])
        G = np.vstack([Gp, Go])
        # outputs as z -> , u -> maps
        Cz = {
            "y": np.hstack([Ccl, Zn((l_, no))]),
            "w": np.hstack([Gx, Zn((q, no))]),
        }
        Du = {
            "y": Yu,
            "w": np.hstack([Gr, Gr, Zn((q, n)), phi_inv if q else Zn((0, 0)), Zn((q, l_)),
                            Zn((q, l_)), Zn((q, n))]) if q else Zn((0, G.shape[1])),
        }
        for key, sl in (("y_hat", obs.output_slice("y_hat")),
                        ("w_hat", obs.output_slice("w_hat")),
                        ("residual", obs.output_slice("residual"))):
            Cz[key] = np.hstack([Doy[sl] @ Ccl, Co[sl]])
            du = Doy[sl] @ Yu
            du[:, :m] += Dor[sl]
            Du[key] = du
        topo = _Topo(F, G, Cz, Du)
        self._topos[connected] = topo
        return topo

    def _discrete(self, connected: frozenset[str], h: float, cols: tuple[int, ...]
                  ) -> tuple[FloatArray, FloatArray]:
        key = (connected, round(h, 12), cols)
        hit = self._disc.get(key)
        if hit is not None:
            return hit
        topo = self._topology(connected)
        G = topo.G[:, list(cols)]
        nz, nu = topo.F.shape[0], G.shape[1]
        aug = np.zeros((nz + nu, nz + nu))
        aug[:nz, :nz] = topo.F * h
        aug[:nz, nz:] = G * h
        if aug.shape[0] >= 200 and np.count_nonzero(aug) < 0.05 * aug.size:
            import scipy.sparse as sp
            import scipy.sparse.linalg as spla

            E = spla.expm(sp.csc_matrix(aug)).toarray()
        else:
            E = sla.expm(aug)
        # entries below DROP_TOL of the largest are set to zero: below double precision
        # relative to the O(1) diagonal of exp(F h), so harmless, and it keeps subnormal
        # numbers out of the products (they are an order of magnitude slower) and makes
        # exp(F h) of a sparse network banded, so that it is stepped as a sparse matrix
        scale = float(np.abs(E).max())
        E[np.abs(E) < DROP_TOL * scale] = 0.0
        out = (np.ascontiguousarray(E[:nz, :nz]), np.ascontiguousarray(E[:nz, nz:]))
        if len(self._disc) > 256:
            self._disc.clear()
        self._disc[key] = out
        return out

    # -- running ----------------------------------------------------------------
    def _reference_vector(self, r: Mapping[str, ArrayLike] | ArrayLike | None) -> FloatArray:
        net = self.network
        if r is None:
            return np.zeros(self.m)
        if isinstance(r, Mapping):
            vec = np.zeros(self.m)
            off = net.offsets["m"]
            for sid, val in r.items():
                if sid not in net.index:
                    raise InvalidOptionError(f"reference for unknown subsystem id {sid!r}")
                k = net.index[sid]
                v = np.atleast_1d(np.asarray(val, dtype=float))
                if v.shape != (off[k + 1] - off[k],):
                    raise InvalidOptionError(
                        f"reference of {sid!r}: expected {off[k + 1] - off[k]} "
                        f"value(s), got {v.shape}")
                vec[off[k]:off[k + 1]] = v
        else:
            vec = np.asarray(r, dtype=float).ravel()
            if vec.shape != (self.m,):
                raise InvalidOptionError(f"reference: expected {self.m} values, got {vec.shape}")
        if not np.all(np.isfinite(vec)):
            raise InvalidOptionError("reference: values must be finite (found NaN or inf)")
        return vec

    def _state(self, v: ArrayLike | None, size: int, name: str) -> FloatArray:
        if v is None:
            return np.zeros(size)
        a = np.asarray(v, dtype=float).ravel()
        if a.shape != (size,):
            raise InvalidOptionError(f"{name}: expected {size} values, got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise InvalidOptionError(f"{name}: values must be finite (found NaN or inf)")
        return a

    def _noise_sigma(self, sigma: Any, size: str) -> FloatArray:
        net = self.network
        total = net.dims[size]
        if sigma is None:
            return np.zeros(total)
        if isinstance(sigma, Mapping):
            out = np.zeros(total)
            off = net.offsets[size]
            for sid, val in sigma.items():
                if sid not in net.index:
                    raise InvalidOptionError(f"noise for unknown subsystem id {sid!r}")
                k = net.index[sid]
                out[off[k]:off[k + 1]] = float(val)
        else:
            out = np.full(total, float(sigma))
        if not (np.all(np.isfinite(out)) and np.all(out >= 0)):
            raise InvalidOptionError("noise standard deviations must be finite and >= 0")
        return out

    def run(
        self,
        t_end: float,
        *,
        reference: Mapping[str, ArrayLike] | ArrayLike | None = None,
        attacks: Sequence[Attack] = (),
        events: Sequence[Event] = (),
        x0: ArrayLike | None = None,
        x_hat0: ArrayLike | None = None,
        noise: Mapping[str, Any] | None = None,
        seed: int | None = None,
        on_step: Callable[[float, FloatArray], Iterable[str]] | None = None,
        restore_after: float | None = None,
    ) -> SimulationResult:
        """Simulate from 0 to ``t_end``.

        Parameters
        ----------
        t_end : float
            Horizon (s), > 0.
        reference : mapping or array_like, optional
            Initial references ``{id: r_i}`` or the stacked vector (default zeros).
        attacks : sequence of Attack
        events : sequence of Event
            Disconnections, reconnections, reference changes.
        x0, x_hat0 : array_like, optional
            Initial plant and observer states (default zeros; ``chi(0) = 0``).
        noise : mapping, optional
            ``{"y": sigma, "x": sigma}`` (numbers or ``{id: number}``).
        seed : int, optional
            Seed of the noise generator.
        on_step : callable, optional
            Closed-loop detection: ``on_step(t, residual)`` is called after each step
            with the residual at ``t`` and returns the ids whose alarm fires; those are
            disconnected from the next step on (and reconnected ``restore_after``
            seconds later when given).
        restore_after : float, optional

        Returns
        -------
        SimulationResult

        Raises
        ------
        InvalidOptionError
            Bad times, overlapping events (disconnecting a disconnected subsystem,
            reconnecting a connected one), unknown ids, NaN in inputs, a negative
            seed; a run whose trajectories would need more than
            :data:`MAX_TRAJECTORY_BYTES` (see :func:`trajectory_size`), before anything
            is allocated.
        """
        net = self.network
        if not (isinstance(t_end, int | float) and math.isfinite(t_end) and t_end > 0):
            raise InvalidOptionError(f"t_end == {t_end!r}, must be a finite number > 0")
        attacks = validate_attacks(net, attacks, t_end)
        r0 = self._reference_vector(reference)
        x = self._state(x0, self.n, "x0")
        xh = self._state(x_hat0, self.n, "x_hat0")
        z = np.concatenate([x, xh, np.zeros(self.no - self.n)])
        for e in events:
            if not isinstance(e, Event):
                raise TypeError(f"events must be Event objects, got {type(e).__name__}")
        evs = sorted(events, key=lambda e: e.time)
        self._check_events(evs, t_end)
        if restore_after is not None and not (math.isfinite(restore_after)
                                              and restore_after > 0):
            raise InvalidOptionError(f"restore_after == {restore_after!r}, must be > 0")
        noise = dict(noise or {})
        unknown = set(noise) - {"y", "x"}
        if unknown:
            raise InvalidOptionError(f"noise keys {sorted(unknown)}: use 'y' and 'x'")
        sig_y = self._noise_sigma(noise.get("y"), "l")
        sig_x = self._noise_sigma(noise.get("x"), "n")
        if seed is not None and not (isinstance(seed, int | np.integer) and seed >= 0):
            raise InvalidOptionError(f"seed == {seed!r}, must be an integer >= 0 or None")
        rng = np.random.default_rng(seed)
        # refuse before allocating anything of the run's length
        size = trajectory_size(net, t_end, self.dt, design=self.design, attacks=attacks,
                               noise={"y": float(np.max(sig_y, initial=0.0)),
                                      "x": float(np.max(sig_x, initial=0.0))},
                               events=evs)
        limit = MAX_TRAJECTORY_BYTES
        if size.nbytes > limit:
            raise InvalidOptionError(
                f"t_end == {t_end:g} with dt == {self.dt:g}: {size.steps:,} steps x "
                f"{size.width} values would need ~{TrajectorySize.gib(size.nbytes)} for the "
                f"trajectory (steps x states; limit MAX_TRAJECTORY_BYTES = "
                f"{TrajectorySize.gib(limit)}); increase dt or shorten t_end")

        # time grid with every breakpoint
        K = int(math.floor(t_end / self.dt + 1e-9))
        grid: FloatArray = np.arange(K + 1, dtype=float) * self.dt
        if grid[-1] < t_end - 1e-12:
            grid = np.append(grid, t_end)
        extra = [e.time for e in evs] + [b for a in attacks for b in a.breakpoints()]
        t = _merge_times(grid, [x for x in extra if x < t_end], t_end)
        del grid

        # input columns actually used
        cols_att = attack_columns(net, attacks)
        m, n, q, l_ = self.m, self.n, self.q, self.l
        base = {"r": 0, "ar": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q,
                "ny": 2 * m + n + q + l_, "nx": 2 * m + n + q + 2 * l_}
        used = list(range(m))
        used += [base["ar"] + c for c in sorted(set(cols_att["r"]))]
        used += [base["x"] + c for c in sorted(set(cols_att["x"]))]
        used += [base["w"] + c for c in sorted(set(cols_att["w"]))]
        used += [base["y"] + c for c in sorted(set(cols_att["y"]))]
        noisy_y = np.nonzero(sig_y)[0]
        noisy_x = np.nonzero(sig_x)[0]
        used += [base["ny"] + int(c) for c in noisy_y]
        used += [base["nx"] + int(c) for c in noisy_x]
        cols = tuple(used)
        pos = {c: k for k, c in enumerate(cols)}

        # input samples (held over each step)
        T = t.size
        U = np.zeros((T, len(cols)))
        U[:, :m] = r0
        current = self._ref_dict(r0)
        for e in (e for e in evs if e.kind == "reference"):  # in time order, cumulative
            current = {**current, **e.reference}
            U[t >= e.time - 1e-12, :m] = self._reference_vector(current)
        for a, c in zip(attacks, [self._attack_col(net, a) for a in attacks], strict=True):
            key = {"r": "ar", "x": "x", "w": "w", "y": "y"}[a.channel]
            U[:, pos[base[key] + c]] += a.value(t)
        if noisy_y.size:
            U[:, [pos[base["ny"] + int(c)] for c in noisy_y]] = \
                rng.standard_normal((T, noisy_y.size)) * sig_y[noisy_y]
        if noisy_x.size:
            U[:, [pos[base["nx"] + int(c)] for c in noisy_x]] = \
                rng.standard_normal((T, noisy_x.size)) * sig_x[noisy_x]

        connected = frozenset(net.ids)
        topology: list[tuple[float, tuple[str, ...]]] = [(0.0, tuple(net.ids))]
        Z = np.zeros((T, z.size))
        Z[0] = z
        topo_idx = np.zeros(T, dtype=np.int64)
        topos = [connected]
        ev_conn = [e for e in evs if e.kind != "reference"]
        alarms: dict[str, float] = {}
        if on_step is None:
            # the topology of every step is known in advance: step through segments of
            # equal (topology, step length) with the input terms in one BLAS-3 product
            ei = 0
            for k in range(T - 1):
                changed = False
                while ei < len(ev_conn) and ev_conn[ei].time <= t[k] + 1e-12:
                    connected = self._apply(connected, ev_conn[ei])
                    ei += 1
                    changed = True
                if changed:
                    topology.append((float(t[k]), tuple(i for i in net.ids if i in connected)))
                    if connected not in topos:
                        topos.append(connected)
                topo_idx[k] = topos.index(connected)
            topo_idx[T - 1] = topo_idx[T - 2] if T > 1 else 0
            h_all = np.round(np.diff(t), 12)
            k = 0
            while k < T - 1:
                j = k
                while j + 1 < T - 1 and topo_idx[j + 1] == topo_idx[k] and \
                        h_all[j + 1] == h_all[k]:
                    j += 1
                Phi, Gam = self._discrete(topos[topo_idx[k]], float(h_all[k]), cols)
                Phi = _stepper(Phi)
                for b in range(k, j + 1, ROW_BLOCK):   # input terms a block at a time
                    stop = min(b + ROW_BLOCK, j + 1)
                    Gu = U[b:stop] @ Gam.T
                    for i in range(b, stop):
                        z = Phi @ z
                        z += Gu[i - b]
                        Z[i + 1] = z
                        if (i & 15) == 0:
                            _flush_subnormal(z)
                k = j + 1
            return self._result(t, Z, U, cols, topo_idx, topos, topology, alarms, attacks)
        ei = 0
        pending: list[tuple[float, str, tuple[str, ...]]] = []
        resid_cache: dict[frozenset[str], tuple[FloatArray, FloatArray]] = {}
        for k in range(T - 1):
            tk = t[k]
            changed = False
            while ei < len(ev_conn) and ev_conn[ei].time <= tk + 1e-12:
                connected = self._apply(connected, ev_conn[ei])
                ei += 1
                changed = True
            for item in sorted(p for p in pending if p[0] <= tk + 1e-12):
                pending.remove(item)
                connected = self._apply(connected, Event(item[0], item[1], item[2]))
                changed = True
            if changed:
                topology.append((float(tk), tuple(i for i in net.ids if i in connected)))
                if connected not in topos:
                    topos.append(connected)
            topo_idx[k] = topos.index(connected)
            Phi, Gam = self._discrete(connected, t[k + 1] - tk, cols)
            z = Phi @ z
            z += Gam @ U[k]
            Z[k + 1] = z
            if (k & 15) == 0:
                _flush_subnormal(z)
            if connected not in resid_cache:
                tp = self._topology(connected)
                resid_cache[connected] = (tp.Cz["residual"], tp.Du["residual"][:, list(cols)])
            Cr, Dr = resid_cache[connected]
            eps = Cr @ z + Dr @ U[k + 1]
            for sid in on_step(float(t[k + 1]), eps):
                if sid in alarms:
                    continue
                alarms[sid] = float(t[k + 1])
                if sid in connected:
                    pending.append((float(t[k + 1]), "disconnect", (sid,)))
                    if restore_after is not None:
                        pending.append((float(t[k + 1]) + restore_after, "reconnect", (sid,)))
        topo_idx[T - 1] = topos.index(connected)
        return self._result(t, Z, U, cols, topo_idx, topos, topology, alarms, attacks)

    @staticmethod
    def _attack_col(net: Network, a: Attack) -> int:
        size = {"x": "n", "w": "q", "y": "l", "r": "m"}[a.channel]
        return int(net.offsets[size][net.index[a.subsystem]] + a.index)

    def _ref_dict(self, r: FloatArray) -> dict[str, tuple[float, ...]]:
        off = self.network.offsets["m"]
        return {sid: tuple(r[off[k]:off[k + 1]]) for k, sid in enumerate(self.network.ids)}

    def _check_events(self, evs: Sequence[Event], t_end: float) -> None:
        net = self.network
        connected = set(net.ids)
        for e in evs:
            if not isinstance(e, Event):
                raise TypeError(f"events must be Event objects, got {type(e).__name__}")
            if e.time >= t_end:
                raise InvalidOptionError(
                    f"{e.kind} event at t = {e.time:g} is outside the horizon "
                    f"[0, {t_end:g})")
            for sid in list(e.subsystems) + list(e.reference):
                if sid not in net.index:
                    raise InvalidOptionError(
                        f"{e.kind} event at t = {e.time:g}: unknown subsystem "
                        f"id {sid!r}; known ids: {', '.join(net.ids)}")
            if e.kind == "reference":
                self._reference_vector({**self._ref_dict(np.zeros(self.m)), **e.reference})
                continue
            if not e.subsystems:
                raise InvalidOptionError(f"{e.kind} event at t = {e.time:g} names no subsystem")
            for sid in e.subsystems:
                if e.kind == "disconnect" and sid not in connected:
                    raise InvalidOptionError(f"overlapping events: {sid!r} is disconnected at "
                                              f"t = {e.time:g} but is not connected then")
                if e.kind == "reconnect" and sid in connected:
                    raise InvalidOptionError(f"overlapping events: {sid!r} is reconnected at "
                                              f"t = {e.time:g} but is connected then")
            if e.kind == "disconnect":
                connected -= set(e.subsystems)
            else:
                connected |= set(e.subsystems)

    @staticmethod
    def _apply(connected: frozenset[str], e: Event) -> frozenset[str]:
        if e.kind == "disconnect":
            return connected - set(e.subsystems)
        return connected | set(e.subsystems)

    def _result(self, t: FloatArray, Z: FloatArray, U: FloatArray, cols: tuple[int, ...],
                topo_idx: NDArray[np.int64], topos: list[frozenset[str]],
                topology: list[tuple[float, tuple[str, ...]]], alarms: dict[str, float],
                attacks: list[Attack]) -> SimulationResult:
        out: dict[str, FloatArray] = {}
        sizes = {"y": self.l, "y_hat": self.l, "residual": self.l, "w": self.q,
                 "w_hat": self.q}
        for key, size in sizes.items():
            arr = np.zeros((t.size, size))
            for j, conn in enumerate(topos):
                rows = np.flatnonzero(topo_idx == j)
                if not rows.size:
                    continue
                tp = self._topology(conn)
                Cz, Du = tp.Cz[key].T, tp.Du[key][:, list(cols)].T
                for b in range(0, rows.size, ROW_BLOCK):   # bounded temporaries
                    r = rows[b:b + ROW_BLOCK]
                    arr[r] = Z[r] @ Cz + U[r] @ Du
            out[key] = arr
        n = self.n
        net = self.network
        names = {"x": _names(net, "n", "x"), "y": _names(net, "l", "y"),
                 "w": _names(net, "q", "w")}
        return SimulationResult(
            t=t, x=Z[:, :n], x_hat=Z[:, n:2 * n],
            chi=Z[:, 2 * n:3 * n] if self.kind == "retrofit" else None,
            y=out["y"], y_hat=out["y_hat"], residual=out["residual"], w=out["w"],
            w_hat=out["w_hat"], topology=topology, alarms=alarms, ids=net.ids,
            design=self.design, signal_names=names, attacks=list(attacks))


def simulate(network: Network, gains: Mapping[str, ArrayLike] | None, t_end: float, *,
             design: str = "retrofit", dt: float = 0.01, **kw: Any) -> SimulationResult:
    """One-call simulation: ``Simulator(network, gains, design=design, dt=dt).run(...)``.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.attacks import parse_attack
    >>> net = radial_feeder(2)
    >>> res = simulate(net, None, 2.0, design="zero",
    ...                attacks=[parse_attack("s1:r[0]:step:1@0.5")])
    >>> bool(abs(res.residual[-1, 0]) > 0)
    True
    """
    return Simulator(network, gains, design=design, dt=dt).run(t_end, **kw)
