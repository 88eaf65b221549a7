"""The stepping of a run (:class:`~retro_lmi.timedomain.simulate.Simulator`): the prepared inputs,
the topology schedule of an open-loop run, the open-loop stepping of one run or a batch
of runs on one time grid, the closed loop, and the result's output signals.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ..attacks import Attack
from .events import Event
from .exact import InputPlan
from .joint import flush_subnormal, stepper
from .results import SimulationResult, column_names, subsystem_slices
from .size import ROW_BLOCK

if TYPE_CHECKING:
    from .simulator import Simulator

__all__ = ["Prepared", "make_result", "run_closed", "schedule", "step_open",
           "step_open_residual"]

FloatArray = NDArray[np.float64]


@dataclass
class Prepared:
    """A run before its stepping: the time grid, the per-step input rows ``W`` (the
    held inputs ``U`` and the ramp and sine terms of ``plan``), the input columns, the
    initial state, the sorted events and the attacks."""

    t: FloatArray
    W: FloatArray
    cols: tuple[int, ...]
    plan: InputPlan
    z0: FloatArray
    events: list[Event]
    attacks: list[Attack]

    @property
    def U(self) -> FloatArray:
        """The held inputs (the first ``len(cols)`` columns of ``W``)."""
        return self.W[:, :len(self.cols)]


def schedule(sim: Simulator, prep: Prepared) -> tuple[NDArray[np.int64], list[frozenset[str]],
                                              list[tuple[float, tuple[str, ...]]]]:
    """The topology of every step of an open-loop run: its index into the list of
    topologies, the list, and the record of changes."""
    net, t = sim.network, prep.t
    T = t.size
    connected = frozenset(net.ids)
    topology: list[tuple[float, tuple[str, ...]]] = [(0.0, tuple(net.ids))]
    topo_idx = np.zeros(T, dtype=np.int64)
    topos = [connected]
    ev_conn = [e for e in prep.events if e.kind != "reference"]
    ei = 0
    for k in range(T - 1):
        changed = False
        while ei < len(ev_conn) and ev_conn[ei].time <= t[k] + 1e-12:
            connected = sim._apply(connected, ev_conn[ei])
            ei += 1
            changed = True
        if changed:
            topology.append((float(t[k]), tuple(i for i in net.ids if i in connected)))
            if connected not in topos:
                topos.append(connected)
        topo_idx[k] = topos.index(connected)
    topo_idx[T - 1] = topo_idx[T - 2] if T > 1 else 0
    return topo_idx, topos, topology

def _segments(t: FloatArray, topo_idx: NDArray[np.int64]) -> Iterable[tuple[int, int, float]]:
    """The runs of steps ``k..j`` (inclusive) of equal topology and step length ``h``."""
    T = t.size
    h_all = np.round(np.diff(t), 12)
    k = 0
    while k < T - 1:
        j = k
        while j + 1 < T - 1 and topo_idx[j + 1] == topo_idx[k] and \
                h_all[j + 1] == h_all[k]:
            j += 1
        yield k, j, float(h_all[k])
        k = j + 1


def step_open(sim: Simulator, preps: Sequence[Prepared], topo_idx: NDArray[np.int64],
               topos: list[frozenset[str]]) -> FloatArray:
    """The states ``(T, nz)`` of one open-loop run, or ``(B, T, nz)`` of ``B``
    runs on the same grid, inputs and schedule: segments of equal (topology, step
    length), the input terms a block of rows at a time in one BLAS-3 product."""
    p0 = preps[0]
    t, cols, plan = p0.t, p0.cols, p0.plan
    T, B = t.size, len(preps)
    single = B == 1
    z = p0.z0.copy() if single else np.stack([p.z0 for p in preps], axis=1)
    # one run: (T, nz); several: (B, T, nz), so that each run's states are contiguous
    Z = np.zeros((T, z.size) if single else (B, T, z.shape[0]))
    if single:
        Z[0] = z
    else:
        Z[:, 0] = z.T
        # the input columns some run uses (in the batch most are zero: the other
        # scenarios' attacks)
        live = np.flatnonzero(np.any([np.any(p.W != 0, axis=0) for p in preps], axis=0))
    block = ROW_BLOCK if single else max(16, ROW_BLOCK // B)
    for k, j, h in _segments(t, topo_idx):
        Phi, Gam = sim._discrete(topos[topo_idx[k]], h, cols, plan)
        Phi = stepper(Phi)
        for b in range(k, j + 1, block):   # input terms a block at a time
            stop = min(b + block, j + 1)
            if single:
                Gu = p0.W[b:stop] @ Gam.T
                for i in range(b, stop):
                    z = Phi @ z
                    z += Gu[i - b]
                    Z[i + 1] = z
                    if (i & 15) == 0:
                        flush_subnormal(z)
                continue
            Wb = np.stack([p.W[b:stop, live] for p in preps], axis=2)  # (rows, k, B)
            Gu = np.matmul(Gam[:, live], Wb)                           # (rows, nz, B)
            for i in range(b, stop):
                z = Phi @ z
                z += Gu[i - b]
                Z[:, i + 1] = z.T
                if (i & 15) == 0:
                    flush_subnormal(z)
    return Z

def step_open_residual(sim: Simulator, preps: Sequence[Prepared],
                       topo_idx: NDArray[np.int64], topos: list[frozenset[str]]
                       ) -> FloatArray:
    """The residuals ``(B, T, l)`` of ``B`` open-loop runs on one grid, inputs and
    schedule, without storing the states: the states of a block of steps are kept in
    a buffer and mapped to the residual (with the output map of each row's topology)
    in one product per block."""
    p0 = preps[0]
    t, cols, plan = p0.t, p0.cols, p0.plan
    T, B = t.size, len(preps)
    z = np.stack([p.z0 for p in preps], axis=1)                 # (nz, B)
    R = np.zeros((B, T, sim.l))
    live = np.flatnonzero(np.any([np.any(p.W != 0, axis=0) for p in preps], axis=0))
    ulive = live[live < len(cols)]                              # held inputs in use
    maps: dict[int, tuple[FloatArray, FloatArray]] = {}

    def residual_rows(lo: int, states: FloatArray) -> None:
        """``R[:, lo:lo + rows]`` from ``states`` ``(B, rows, nz)``."""
        rows = states.shape[1]
        idx = topo_idx[lo:lo + rows]
        for j in np.unique(idx):
            j = int(j)
            if j not in maps:
                tp = sim._topology(topos[j])
                maps[j] = (tp.Cz["residual"].T,
                           tp.Du["residual"][:, [cols[int(c)] for c in ulive]].T)
            Cz, Du = maps[j]
            if idx[0] == idx[-1]:            # one topology: slices, no copies
                sel: Any = slice(0, rows)
                at: Any = slice(lo, lo + rows)
            else:
                sel = np.flatnonzero(idx == j)
                at = lo + sel
            Ub = np.stack([p.W[at][:, ulive] for p in preps])          # (B, r, k)
            R[:, at] = np.matmul(states[:, sel], Cz) + np.matmul(Ub, Du)

    residual_rows(0, z.T[:, None, :])
    block = max(16, min(ROW_BLOCK, (8 * 1024**2) // max(1, 8 * z.size)))
    buf = np.zeros((B, block, z.shape[0]))
    for k, j, h in _segments(t, topo_idx):
        Phi, Gam = sim._discrete(topos[topo_idx[k]], h, cols, plan)
        Phi = stepper(Phi)
        for b in range(k, j + 1, block):
            stop = min(b + block, j + 1)
            Wb = np.stack([p.W[b:stop, live] for p in preps], axis=2)  # (rows, k, B)
            Gu = np.matmul(Gam[:, live], Wb)                           # (rows, nz, B)
            for i in range(b, stop):
                z = Phi @ z
                z += Gu[i - b]
                buf[:, i - b] = z.T
                if (i & 15) == 0:
                    flush_subnormal(z)
            residual_rows(b + 1, buf[:, :stop - b])
    return R


def run_closed(sim: Simulator, prep: Prepared,
                on_step: Callable[[float, FloatArray], Iterable[str]],
                restore_after: float | None) -> SimulationResult:
    """A closed-loop run: step by step, ``on_step`` may disconnect subsystems."""
    net, t, W, U, cols, plan = (sim.network, prep.t, prep.W, prep.U, prep.cols,
                                prep.plan)
    T = t.size
    z = prep.z0.copy()
    connected = frozenset(net.ids)
    topology: list[tuple[float, tuple[str, ...]]] = [(0.0, tuple(net.ids))]
    Z = np.zeros((T, z.size))
    Z[0] = z
    topo_idx = np.zeros(T, dtype=np.int64)
    topos = [connected]
    ev_conn = [e for e in prep.events if e.kind != "reference"]
    alarms: dict[str, float] = {}
    ei = 0
    pending: list[tuple[float, str, tuple[str, ...]]] = []
    resid_cache: dict[frozenset[str], tuple[FloatArray, FloatArray]] = {}
    for k in range(T - 1):
        tk = t[k]
        changed = False
        while ei < len(ev_conn) and ev_conn[ei].time <= tk + 1e-12:
            connected = sim._apply(connected, ev_conn[ei])
            ei += 1
            changed = True
        for item in sorted(p for p in pending if p[0] <= tk + 1e-12):
            pending.remove(item)
            connected = sim._apply(connected, Event(item[0], item[1], item[2]))
            changed = True
        if changed:
            topology.append((float(tk), tuple(i for i in net.ids if i in connected)))
            if connected not in topos:
                topos.append(connected)
        topo_idx[k] = topos.index(connected)
        Phi, Gam = sim._discrete(connected, t[k + 1] - tk, cols, plan)
        z = Phi @ z
        z += Gam @ W[k]
        Z[k + 1] = z
        if (k & 15) == 0:
            flush_subnormal(z)
        if connected not in resid_cache:
            tp = sim._topology(connected)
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
    return make_result(sim, t, Z, U, cols, topo_idx, topos, topology, alarms,
                        prep.attacks)


def make_result(sim: Simulator, t: FloatArray, Z: FloatArray | None, U: FloatArray,
                cols: tuple[int, ...], topo_idx: NDArray[np.int64],
                topos: list[frozenset[str]], topology: list[tuple[float, tuple[str, ...]]],
                alarms: dict[str, float], attacks: list[Attack],
                residual: FloatArray | None = None) -> SimulationResult:
    """The result of a run from its states ``Z`` (every output signal), or, with
    ``Z = None``, from its ``residual`` alone (the other signals zero-width arrays:
    see :meth:`Simulator.run_batch`)."""
    T = t.size
    out: dict[str, FloatArray] = {}
    if Z is None:
        assert residual is not None
        empty = np.zeros((T, 0))
        out = {"y": empty, "y_hat": empty, "residual": residual, "w": empty,
               "w_hat": empty}
        Zx = Zh = empty
        chi = empty if sim.kind == "retrofit" else None
    else:
        sizes = {"y": sim.l, "y_hat": sim.l, "residual": sim.l, "w": sim.q, "w_hat": sim.q}
        # the runs of equal topology, as slices (no copies of the states), and only the
        # input columns that are not zero throughout (a batch carries every scenario's
        # attack columns)
        cuts = [0, *(np.flatnonzero(np.diff(topo_idx)) + 1).tolist(), T]
        live = np.flatnonzero(np.any(U != 0, axis=0))
        Ul = U[:, live]
        cols_l = [cols[int(c)] for c in live]
        for key, size in sizes.items():
            arr = np.zeros((T, size))
            maps: dict[int, tuple[FloatArray, FloatArray]] = {}
            for lo, hi in zip(cuts[:-1], cuts[1:], strict=True):
                j = int(topo_idx[lo])
                if j not in maps:
                    tp = sim._topology(topos[j])
                    maps[j] = (tp.Cz[key].T, tp.Du[key][:, cols_l].T)
                Cz, Du = maps[j]
                for b in range(lo, hi, ROW_BLOCK):   # bounded temporaries
                    e = min(b + ROW_BLOCK, hi)
                    arr[b:e] = Z[b:e] @ Cz + Ul[b:e] @ Du
            out[key] = arr
        n = sim.n
        Zx, Zh = Z[:, :n], Z[:, n:2 * n]
        chi = Z[:, 2 * n:3 * n] if sim.kind == "retrofit" else None
    net = sim.network
    return SimulationResult(
        t=t, x=Zx, x_hat=Zh, chi=chi,
        y=out["y"], y_hat=out["y_hat"], residual=out["residual"], w=out["w"],
        w_hat=out["w_hat"], topology=topology, alarms=alarms, ids=net.ids,
        design=sim.design, signal_names=column_names(net), attacks=list(attacks),
        slices=subsystem_slices(net), sample_period=net.dt)
