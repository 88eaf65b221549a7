"""The simulator: plant plus distributed observer, stepped exactly between events.

See :mod:`retro_lmi.timedomain.simulate` for the model, the topology, the discretisation and the
noise.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...exceptions import InvalidOptionError
from ...io import NetworkLike, as_gains, as_network, check_gains
from ...options import as_list, check_scalar
from ...system import Network
from ..attacks import TIME_TOL, Attack, attack_column, attack_columns, validate_attacks
from .events import Event
from .exact import HOLD, InputPlan, discretise_exact, input_plan, step_inputs
from .initial import InitialValue, observer_start
from .joint import JointMatrices, joint_matrices
from .noise import parse_noise
from .results import SimulationResult
from .size import MIN_DT, OBSERVER_KIND, DesignName, TrajectorySize, trajectory_size
from .stepping import (
    Prepared,
    make_result,
    run_closed,
    schedule,
    step_open,
    step_open_residual,
)

__all__ = ["AFTER_CUT", "AfterCut", "Simulator", "sample_step", "simulate"]

FloatArray = NDArray[np.float64]
#: What the detection unit does after a cut (see :class:`Simulator`).
AfterCut = Literal["separate", "unchanged"]
AFTER_CUT: tuple[AfterCut, ...] = ("separate", "unchanged")
#: (plant topology, observer topology): the key of the cached joint matrices.
_TopologyKey = tuple[frozenset[str], frozenset[str]]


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




class Simulator:
    """Plant plus distributed observer, with cached discretisations per topology.

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    gains : Design or mapping, optional
        A :class:`~retro_lmi.observers.designs.Design` or ``{id: H_i}``; required
        unless ``design="zero"``.
    design : {"retrofit", "conventional", "naive", "zero", "eq2"}
        ``retrofit`` uses eq. 6; the others eq. 2 (``zero`` with ``H_i = 0``).
    dt : float
        Nominal step (s).
    after_cut : {"separate", "unchanged"}
        What the detection unit does when a subsystem is disconnected (see
        :mod:`retro_lmi.timedomain.simulate`, "Topology and disconnection"): ``separate``
        (default) reconfigures it with the plant, so the disconnected subsystem's
        observer keeps monitoring the island on its own and the others run on the
        remaining network; ``unchanged`` keeps every observer's couplings of the full
        network (the observers keep exchanging ``w_hat`` across the cut).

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

    def __init__(self, network: NetworkLike, gains: Any = None, *,
                 design: DesignName = "retrofit", dt: float | None = None,
                 after_cut: AfterCut = "separate") -> None:
        if after_cut not in AFTER_CUT:
            raise InvalidOptionError(f"after_cut == {after_cut!r}: use "
                                     f"{' or '.join(AFTER_CUT)}")
        if design not in OBSERVER_KIND:
            raise InvalidOptionError(f"design {design!r}: use {', '.join(OBSERVER_KIND)}")
        network = as_network(network)
        dt = sample_step(network, dt)
        if design == "zero" or gains is None:
            if design != "zero":
                raise InvalidOptionError(f"design {design!r} needs gains")
            gains = {s.id: np.zeros((s.n, s.l)) for s in network.subsystems}
        gains = as_gains(gains)
        check_gains(network, gains)
        self.network = network
        self.gains = {k: np.asarray(v, dtype=float) for k, v in gains.items()}
        self.design = design
        self.kind = OBSERVER_KIND[design]
        self.dt = float(dt)
        self.after_cut: AfterCut = after_cut
        self._topos: dict[_TopologyKey, JointMatrices] = {}
        self._disc: dict[tuple[_TopologyKey, float, tuple[int, ...], InputPlan],
                         tuple[FloatArray, FloatArray]] = {}
        d = network.dims
        self.n, self.l, self.q, self.m = d["n"], d["l"], d["q"], d["m"]
        self.no = self.n * (2 if self.kind == "retrofit" else 1)

    # -- continuous-time matrices -------------------------------------------------
    def observer_topology(self, connected: frozenset[str]) -> frozenset[str]:
        """The subsystems whose observers are coupled when the plant's connected
        subsystems are ``connected``: the same set (``after_cut="separate"``) or all
        (``"unchanged"``)."""
        return connected if self.after_cut == "separate" else frozenset(self.network.ids)

    def _topology(self, connected: frozenset[str]) -> JointMatrices:
        """The joint matrices when the plant's connected subsystems are ``connected``
        (the observer's topology follows from :attr:`after_cut`)."""
        key = (connected, self.observer_topology(connected))
        topo = self._topos.get(key)
        if topo is None:
            topo = joint_matrices(self.network, connected, self.gains, self.kind,
                                  observer_connected=key[1])
            self._topos[key] = topo
        return topo

    def _discrete(self, connected: frozenset[str], h: float, cols: tuple[int, ...],
                  plan: InputPlan = HOLD) -> tuple[FloatArray, FloatArray]:
        key = ((connected, self.observer_topology(connected)), round(h, 12), cols, plan)
        hit = self._disc.get(key)
        if hit is not None:
            return hit
        if self.network.is_discrete:
            # the difference equations themselves: one step is one sample
            topo = self._topology(connected)
            out = (np.ascontiguousarray(topo.F),
                   np.ascontiguousarray(topo.G[:, list(cols)]))
        else:
            out = discretise_exact(self._topology(connected), h, cols, plan)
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

    def run(
        self,
        t_end: float,
        *,
        reference: Mapping[str, ArrayLike] | ArrayLike | None = None,
        attacks: Sequence[Attack] = (),
        events: Sequence[Event] = (),
        x0: InitialValue = None,
        x_hat0: InitialValue = None,
        e0: InitialValue = None,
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
        attacks : Attack or sequence of Attack
        events : Event or sequence of Event
            Disconnections, reconnections, reference changes.
        x0 : array_like or mapping, optional
            Initial plant state: the stacked vector or ``{id: x_i(0)}`` (default
            zeros; ids left out start at zero).
        e0 : array_like or mapping, optional
            Initial estimation error ``e(0) = x_hat(0) - x(0)`` (same forms): the
            observers start at ``x_hat0 = x0 + e0``.
        x_hat0 : array_like or mapping, optional
            The observers' initial state itself, instead of ``e0`` (not both). With
            neither, the observers start at zero (``e(0) = -x0``, as before ``e0``
            existed). The retrofit compensator always starts at ``chi(0) = 0``.
        noise : mapping, optional
            ``{"y": spec, "x": spec}``: measurement and process noise, a standard
            deviation or ``{id: std, stds or covariance}``
            (:mod:`retro_lmi.timedomain.simulate.noise`).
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
        prep = self._prepare(t_end, reference=reference, attacks=attacks, events=events,
                             x0=x0, x_hat0=x_hat0, e0=e0, noise=noise, seed=seed,
                             restore_after=restore_after)
        if on_step is None:
            # the topology of every step is known in advance
            topo_idx, topos, topology = schedule(self, prep)
            Z = step_open(self, [prep], topo_idx, topos)
            return make_result(self, prep.t, Z, prep.U, prep.cols, topo_idx, topos, topology, {},
                                prep.attacks)
        return run_closed(self, prep, on_step, restore_after)

    def run_batch(
        self,
        t_end: float,
        scenarios: Iterable[Sequence[Attack]],
        *,
        batch_bytes: int | None = None,
        signals: Literal["all", "residual"] = "all",
        seeds: Sequence[int] | None = None,
        **kw: Any,
    ) -> Iterator[SimulationResult]:
        """Open-loop runs, one per attack list of ``scenarios``, stepped together.

        Each result is that of ``run(t_end, attacks=scenario, **kw)`` (same grid,
        same noise samples for the same ``seed``) to rounding: the scenarios that
        share a time grid are stepped as the columns of one state matrix (one sparse
        matrix-matrix product per step instead of one matrix-vector product per
        scenario), with the input columns of every scenario's attacks.

        Parameters
        ----------
        t_end : float
        scenarios : iterable of sequences of Attack
        batch_bytes : int, optional
            Memory for the trajectories of the scenarios stepped at once (default
            :data:`BATCH_BYTES`); at least one scenario is stepped at a time.
        signals : {"all", "residual"}
            ``"residual"``: only ``t``, ``residual``, ``topology`` and ``attacks`` of
            each result are filled (the states and the other signals are zero-width
            arrays): the states are never stored, so many more scenarios are stepped
            at once (what a Monte Carlo or an isolation analysis needs).
        seeds : sequence of int, optional
            One noise seed per scenario (instead of ``seed``, which gives every
            scenario the same noise samples): independent noise runs stepped together.
        **kw
            The other arguments of :meth:`run` (not ``on_step`` nor
            ``restore_after``: a closed loop is one run at a time).

        Yields
        ------
        SimulationResult
            In the order of ``scenarios``.

        Raises
        ------
        InvalidOptionError
            As :meth:`run`; ``on_step`` or ``restore_after`` given.
        """
        bad = {"on_step", "restore_after"} & set(kw)
        if bad:
            raise InvalidOptionError(f"run_batch: {', '.join(sorted(bad))} need a closed "
                                     "loop, one run at a time: use run")
        scen = [list(s) for s in scenarios]
        if seeds is not None:
            seeds = list(seeds)
            if "seed" in kw:
                raise InvalidOptionError("run_batch: give seed or seeds, not both")
            if len(seeds) != len(scen):
                raise InvalidOptionError(f"run_batch: {len(seeds)} seeds for {len(scen)} "
                                         "scenarios")
        if not scen:
            return
        extra = self._attack_input_cols([a for s in scen for a in s])
        from . import BATCH_BYTES

        if signals not in ("all", "residual"):
            raise InvalidOptionError(f"signals {signals!r}: use all or residual")
        budget = BATCH_BYTES if batch_bytes is None else int(batch_bytes)
        steps = int(math.floor(float(t_end) / self.dt + 1e-9)) + 2
        # per scenario: its states (or residuals) and its input rows
        per = steps * ((self.n + self.no) if signals == "all" else self.l) * 8 + \
            steps * (self.m + len(extra) + 2) * 8
        size = max(1, min(len(scen), budget // max(per, 1)))
        for c in range(0, len(scen), size):
            preps = [self._prepare(t_end, attacks=s, extra_cols=extra, **kw)
                     if seeds is None else
                     self._prepare(t_end, attacks=s, extra_cols=extra, seed=seeds[c + i],
                                   **kw)
                     for i, s in enumerate(scen[c:c + size])]
            g0 = 0
            while g0 < len(preps):   # consecutive scenarios with the same grid and plan
                g1 = g0 + 1
                while g1 < len(preps) and preps[g1].plan == preps[g0].plan and \
                        preps[g1].t.shape == preps[g0].t.shape and \
                        np.array_equal(preps[g1].t, preps[g0].t):
                    g1 += 1
                group = preps[g0:g1]
                topo_idx, topos, topology = schedule(self, group[0])
                if signals == "residual":
                    R = step_open_residual(self, group, topo_idx, topos)
                    for b, p in enumerate(group):
                        yield make_result(self, p.t, None, p.U, p.cols, topo_idx, topos,
                                          list(topology), {}, p.attacks, residual=R[b])
                    del R
                else:
                    Z = step_open(self, group, topo_idx, topos)
                    for b, p in enumerate(group):
                        Zb = Z if Z.ndim == 2 else Z[b]
                        yield make_result(self, p.t, Zb, p.U, p.cols, topo_idx, topos,
                                          list(topology), {}, p.attacks)
                    del Z
                g0 = g1
            del preps

    def _attack_input_cols(self, attacks: Sequence[Attack]) -> tuple[int, ...]:
        """The joint input columns of ``attacks`` (see :func:`joint_matrices`)."""
        cols_att = attack_columns(self.network, attacks)
        m, n, q = self.m, self.n, self.q
        base = {"r": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q}
        return tuple(sorted({base[ch] + c for ch in ("r", "x", "w", "y")
                             for c in cols_att[ch]}))

    def _prepare(self, t_end: float, *, reference: Any = None,
                 attacks: Sequence[Attack] = (), events: Sequence[Event] = (),
                 x0: InitialValue = None, x_hat0: InitialValue = None,
                 e0: InitialValue = None, noise: Mapping[str, Any] | None = None,
                 seed: int | None = None, restore_after: float | None = None,
                 extra_cols: Iterable[int] = ()) -> Prepared:
        """Everything of a run before the stepping: checks, the time grid, the input
        samples (``extra_cols``: more joint input columns to carry, zero)."""
        net = self.network
        check_scalar(t_end, "t_end", minimum=0.0)
        attacks = validate_attacks(net, attacks, t_end)
        r0 = self._reference_vector(reference)
        x, xh = observer_start(net, x0, e0, x_hat0)
        z = np.concatenate([x, xh, np.zeros(self.no - self.n)])
        events = as_list(events, "events", single=(Event,))
        for e in events:
            if not isinstance(e, Event):
                raise TypeError(f"events must be Event objects, got {type(e).__name__}")
        evs = sorted(events, key=lambda e: e.time)
        self._check_events(evs, t_end)
        if restore_after is not None and not (math.isfinite(restore_after)
                                              and restore_after > 0):
            raise InvalidOptionError(f"restore_after == {restore_after!r}, must be > 0")
        noise_m = parse_noise(net, noise)
        if seed is not None and not (isinstance(seed, int | np.integer) and seed >= 0):
            raise InvalidOptionError(f"seed == {seed!r}, must be an integer >= 0 or None")
        rng = np.random.default_rng(seed)
        # refuse before allocating anything of the run's length
        size = trajectory_size(net, t_end, self.dt, design=self.design, attacks=attacks,
                               noise=noise_m.summary(),
                               events=evs)
        from . import MAX_TRAJECTORY_BYTES as limit  # read at each run: it can be changed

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
        if net.is_discrete:
            # samples only: an attack is sampled (and held) at each instant k dt, and
            # events act at samples (checked in _check_events)
            t = grid[: K + 1]
        else:
            extra = [e.time for e in evs] + [b for a in attacks for b in a.breakpoints()]
            t = _merge_times(grid, [x for x in extra if x < t_end], t_end)
        del grid

        # input columns actually used
        m, n, q, l_ = self.m, self.n, self.q, self.l
        base = {"r": 0, "ar": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q,
                "ny": 2 * m + n + q + l_, "nx": 2 * m + n + q + 2 * l_}
        used = list(range(m)) + list(self._attack_input_cols(attacks))
        noisy_y, noisy_x = noise_m.y.active, noise_m.x.active
        used += [base["ny"] + int(c) for c in noisy_y]
        used += [base["nx"] + int(c) for c in noisy_x]
        cols = tuple(sorted(set(used) | set(extra_cols)))
        pos = {c: k for k, c in enumerate(cols)}

        # input samples at the step starts, and the ramp slopes and sine terms that
        # make the step exact (see retro_lmi.timedomain.simulate.exact): W = [U | extra]
        T = t.size
        att_pos = [pos[base[{"r": "ar", "x": "x", "w": "w", "y": "y"}[a.channel]]
                       + self._attack_col(net, a)] for a in attacks]
        plan = HOLD if net.is_discrete else input_plan(attacks, att_pos)
        W = np.zeros((T, len(cols) + plan.width))
        U = W[:, :len(cols)]
        W[:, len(cols):] = step_inputs(plan, attacks, att_pos, t)
        U[:, :m] = r0
        current = self._ref_dict(r0)
        for e in (e for e in evs if e.kind == "reference"):  # in time order, cumulative
            current = {**current, **e.reference}
            U[t >= e.time - 1e-12, :m] = self._reference_vector(current)
        for a, p in zip(attacks, att_pos, strict=True):
            U[:, p] += a.value(t)
        if noisy_y.size:
            U[:, [pos[base["ny"] + int(c)] for c in noisy_y]] = \
                noise_m.y.draw(rng, T)
        if noisy_x.size:
            U[:, [pos[base["nx"] + int(c)] for c in noisy_x]] = \
                noise_m.x.draw(rng, T)

        return Prepared(t, W, cols, plan, z, evs, list(attacks))

    @staticmethod
    def _attack_col(net: Network, a: Attack) -> int:
        return attack_column(net, a)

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
            if net.dt is not None and abs(e.time / net.dt - round(e.time / net.dt)) \
                    > TIME_TOL / net.dt:
                raise InvalidOptionError(
                    f"{e.kind} event at t = {e.time:g}: not a sample instant of the "
                    f"discrete network (dt = {net.dt:g} s); events act at samples k dt")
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



def sample_step(network: Network, dt: float | None) -> float:
    """The simulation step of ``network``: ``dt`` (default 0.01 s) in continuous time;
    in discrete time the sampling period (a ``dt`` that differs is refused).

    Parameters
    ----------
    network : Network
    dt : float or None

    Returns
    -------
    float

    Raises
    ------
    InvalidOptionError
        ``dt`` not finite and >= :data:`MIN_DT`, or not the period of a discrete network.
    """
    if network.dt is not None:
        if dt is not None and abs(float(dt) - network.dt) > TIME_TOL:
            raise InvalidOptionError(f"dt == {dt!r}: a discrete-time network steps at its "
                                     f"sampling period, dt = {network.dt:g} s (give that "
                                     "or nothing)")
        return float(network.dt)
    step = 0.01 if dt is None else check_scalar(dt, "dt", minimum=0.0)
    if step < MIN_DT:
        raise InvalidOptionError(f"dt == {dt!r} is below {MIN_DT:g} s, the smallest "
                                 f"step (times are matched to {TIME_TOL:g} s)")
    return step


def simulate(network: NetworkLike, gains: Any, t_end: float, *,
             design: DesignName = "retrofit", dt: float | None = None,
             after_cut: AfterCut = "separate", **kw: Any) -> SimulationResult:
    """One-call simulation: ``Simulator(network, gains, design=design, dt=dt,
    after_cut=after_cut).run(...)``.

    Parameters
    ----------
    network : Network, FeederModel or path
        Anything :func:`retro_lmi.io.as_network` takes.
    gains : Design, mapping or None
        As for :class:`Simulator`.
    t_end : float
        Horizon (s).
    design, dt, after_cut
        As for :class:`Simulator`.
    **kw
        Passed to :meth:`Simulator.run` (``attacks``, ``events``, ``noise``, ...).

    Returns
    -------
    SimulationResult

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> net = radial_feeder(2)
    >>> res = simulate(net, None, 2.0, design="zero",
    ...                attacks=[parse_attack("s1:r[0]:step:1@0.5")])
    >>> bool(abs(res.residual[-1, 0]) > 0)
    True
    """
    return Simulator(network, gains, design=design, dt=dt,
                     after_cut=after_cut).run(t_end, **kw)
