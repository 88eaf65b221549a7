"""Tests for :mod:`retro_lmi.timedomain.simulate` (and the figures of :mod:`retro_lmi.plotting`).

References are independent of the simulator's matrices: closed forms of scalar
systems, equilibria solved from the raw model equations, and a fine
``scipy.integrate.solve_ivp`` run whose right-hand side is assembled here from the
model equations (the algebraic loop is solved with numpy at every call).
"""

from __future__ import annotations

import functools
import itertools
import math
import os
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pytest
import scipy.linalg as sla
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from retro_lmi.exceptions import BadInputError, DimensionError, FormatError, InvalidOptionError
from retro_lmi.generators import radial_feeder, random_network
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.resilience import check_brute_force
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack
from retro_lmi.timedomain.detect import residual_dc_gain
from retro_lmi.timedomain.simulate import (
    Event,
    SimulationResult,
    Simulator,
    disconnect,
    reconnect,
    set_reference,
    simulate,
)
from retro_lmi.verification import verify_gains

Mats = dict[str, np.ndarray]


# ================================================================ reference model
class RefModel:
    """Eq. 1 plant and the eq. 2 / eq. 6 observers, assembled from raw matrices.

    ``subs`` is a list of ``(id, {A, L, W, C, B, Z, U, E, D})`` and ``cpl`` a dict
    ``{(to, from): M}``; nothing here uses retro_lmi's matrices.
    """

    def __init__(self, subs: list[tuple[str, Mats]], cpl: dict[tuple[str, str], Any],
                 gains: dict[str, np.ndarray], kind: str) -> None:
        self.ids = [sid for sid, _ in subs]
        self.kind = kind
        self.mats = {k: sla.block_diag(*[np.atleast_2d(np.asarray(m[k], dtype=float))
                                         if np.size(m[k]) else np.zeros(np.shape(m[k]))
                                         for _, m in subs])
                     for k in "ALWCBZUED"}
        self.sz = {k: [np.shape(m[key])[ax] for _, m in subs]
                   for k, key, ax in (("n", "A", 0), ("p", "L", 1), ("q", "W", 0),
                                      ("l", "C", 0), ("m", "B", 1))}
        self.off = {k: np.concatenate([[0], np.cumsum(v)]).astype(int)
                    for k, v in self.sz.items()}
        self.cpl = {k: np.atleast_2d(np.asarray(v, dtype=float)) for k, v in cpl.items()}
        self.H = sla.block_diag(*[np.asarray(gains[sid], dtype=float) for sid in self.ids])
        self.n = int(self.off["n"][-1])

    def coupling(self, connected: set[str]) -> np.ndarray:
        """``M`` with every coupling to or from a disconnected subsystem removed."""
        M = np.zeros((self.off["p"][-1], self.off["q"][-1]))
        for (to, frm), Mij in self.cpl.items():
            if to in connected and frm in connected:
                i, j = self.ids.index(to), self.ids.index(frm)
                M[self.off["p"][i]:self.off["p"][i + 1],
                  self.off["q"][j]:self.off["q"][j + 1]] = Mij
        return M

    def _loop(self, M: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Solve ``w = rhs + Z v``, ``v = M w`` for ``(w, v)``."""
        Z = self.mats["Z"]
        w = np.linalg.solve(np.eye(Z.shape[0]) - Z @ M, rhs)
        return w, M @ w

    def signals(self, z: np.ndarray, r: np.ndarray, att: dict[str, np.ndarray],
                connected: set[str]) -> dict[str, np.ndarray]:
        """Derivatives and outputs at state ``z = [x, x_hat(, chi)]``."""
        A, L, W, C, B, _, U, E, D = (self.mats[k] for k in "ALWCBZUED")
        n = self.n
        x, xh = z[:n], z[n:2 * n]
        chi = z[2 * n:3 * n] if self.kind == "retrofit" else np.zeros(n)
        M = self.coupling(connected)
        rp = r + att["r"]                     # the plant sees the fabricated reference
        w, v = self._loop(M, W @ x + U @ rp + att["w"])
        y = C @ x + E @ v + D @ rp + att["y"]
        wh, vh = self._loop(M, W @ xh + U @ r - W @ chi)   # nu = -W chi (zero for eq. 2)
        yh = C @ xh + E @ vh + D @ r
        mu = self.H @ (yh - y)
        out = {"x": x, "x_hat": xh, "y": y, "y_hat": yh, "residual": y - yh, "w": w,
               "w_hat": wh, "dx": A @ x + L @ v + B @ rp + att["x"],
               "dxh": A @ xh + L @ vh + B @ r + mu, "dchi": A @ chi + mu}
        return out

    def rhs(self, z: np.ndarray, r: np.ndarray, att: dict[str, np.ndarray],
            connected: set[str]) -> np.ndarray:
        s = self.signals(z, r, att, connected)
        parts = [s["dx"], s["dxh"]] + ([s["dchi"]] if self.kind == "retrofit" else [])
        return np.concatenate(parts)

    def equilibrium_residual(self, channel: str, col: int) -> np.ndarray:
        """Steady-state residual under a unit constant attack on ``channel[col]`` with
        ``r = 0``, all connected: one linear solve of the raw equilibrium equations in
        the unknowns ``(x, w, v, x_hat, w_hat, v_hat[, chi])``."""
        A, L, W, C, B, Z, U, E, D = (self.mats[k] for k in "ALWCBZUED")
        H, n = self.H, self.n
        p, q = Z.shape[1], Z.shape[0]
        M = self.coupling(set(self.ids))
        a = {"x": np.zeros(n), "w": np.zeros(q), "y": np.zeros(C.shape[0]),
             "r": np.zeros(U.shape[1])}
        a[channel][col] = 1.0
        retro = self.kind == "retrofit"
        sizes = [n, q, p, n, q, p] + ([n] if retro else [])
        o = np.concatenate([[0], np.cumsum(sizes)]).astype(int)
        X, Wb, V, XH, WH, VH, CH = ([(int(o[k]), int(o[k + 1])) for k in range(len(sizes))]
                                    + ([] if retro else [(0, 0)]))
        N = int(o[-1])
        rows, rhs = [], []

        def eq(blocks: list[tuple[tuple[int, int], np.ndarray]], b: np.ndarray) -> None:
            R = np.zeros((b.size, N))
            for (c0, c1), mat in blocks:
                R[:, c0:c1] += mat
            rows.append(R)
            rhs.append(b)

        Iq, Ip = np.eye(q), np.eye(p)
        eq([(X, A), (V, L)], -(a["x"] + B @ a["r"]))                          # x' = 0
        eq([(Wb, Iq), (X, -W), (V, -Z)], U @ a["r"] + a["w"])                 # w
        eq([(V, Ip), (Wb, -M)], np.zeros(p))                                  # v = M w
        # mu = H (y_hat - y) = H (C xh + E vh - C x - E v - D a_r - a_y)
        mu = [(XH, H @ C), (VH, H @ E), (X, -H @ C), (V, -H @ E)]
        mu_b = H @ (D @ a["r"] + a["y"])
        eq([(XH, A), (VH, L)] + mu, mu_b)                                     # x_hat' = 0
        eq([(WH, Iq), (XH, -W), (VH, -Z)] + ([(CH, W)] if retro else []),
           np.zeros(q))                                                       # w_hat
        eq([(VH, Ip), (WH, -M)], np.zeros(p))                                 # v_hat
        if retro:
            eq([(CH, A)] + mu, mu_b)                                          # chi' = 0
        sol = np.linalg.solve(np.vstack(rows), np.concatenate(rhs))

        def part(c: tuple[int, int]) -> np.ndarray:
            return sol[c[0]:c[1]]

        y = C @ part(X) + E @ part(V) + D @ a["r"] + a["y"]
        yh = C @ part(XH) + E @ part(VH)
        return y - yh


def _attack_value(a: Attack, t: float) -> float:
    """Piecewise-constant waveforms, written out here."""
    s = t - a.start
    if s < 0:
        return 0.0
    if a.kind == "step":
        return a.amplitude
    if a.kind == "pulse":
        return a.amplitude if s < a.duration else 0.0
    if a.kind == "array":
        if s >= a.times[-1] and not a.hold_last:
            return 0.0
        k = max(i for i, ti in enumerate(a.times) if ti <= s)
        return a.values[k]
    raise AssertionError(a.kind)


def _subs_to_network(subs: list[tuple[str, Mats]], cpl: dict) -> Network:
    return Network([Subsystem(sid, **m) for sid, m in subs], cpl)


def _algebraic_model(seed: int = 7) -> tuple[list[tuple[str, Mats]], dict]:
    """Three subsystems of different sizes in a ring with Z, E, U, D != 0."""
    g = np.random.default_rng(seed)
    dims = {"s1": (2, 1, 2, 1, 1), "s2": (1, 2, 1, 2, 1), "s3": (2, 1, 1, 1, 2)}  # n p q l m

    def stable(n: int) -> np.ndarray:
        r = g.standard_normal((n, n))
        return r - (np.linalg.eigvals(r).real.max() + 1.0) * np.eye(n)

    subs = []
    for sid, (n, p, q, l_, m) in dims.items():
        subs.append((sid, {
            "A": stable(n), "L": g.standard_normal((n, p)), "W": g.standard_normal((q, n)),
            "C": g.standard_normal((l_, n)), "B": g.standard_normal((n, m)),
            "Z": 0.3 * g.standard_normal((q, p)), "U": 0.5 * g.standard_normal((q, m)),
            "E": 0.4 * g.standard_normal((l_, p)), "D": 0.5 * g.standard_normal((l_, m))}))
    pq = {sid: (d[1], d[2]) for sid, d in dims.items()}
    cpl = {}
    for to, frm in itertools.permutations(dims, 2):
        cpl[(to, frm)] = 0.4 * g.standard_normal((pq[to][0], pq[frm][1]))
    return subs, cpl


def _triangle() -> tuple[list[tuple[str, Mats]], dict]:
    """A_i = -3, L = W = C = B = 1, M12 = M21 = 2, M23 = -3, M32 = 3 (brief example)."""
    one = np.ones((1, 1))
    subs = [(f"s{k}", {"A": -3 * one, "L": one, "W": one, "C": one, "B": one,
                       "Z": 0 * one, "U": 0 * one, "E": 0 * one, "D": 0 * one})
            for k in (1, 2, 3)]
    cpl = {("s1", "s2"): [[2.0]], ("s2", "s1"): [[2.0]], ("s2", "s3"): [[-3.0]],
           ("s3", "s2"): [[3.0]]}
    return subs, cpl


# ====================================================== closed forms, scalar system
def _scalar(a: float = 2.0, b: float = 3.0, c: float = 1.5) -> Network:
    return Network([Subsystem("s", [[-a]], [[0.0]], [[0.0]], [[c]], B=[[b]])])


def test_step_response_of_reference_closed_form() -> None:
    a, b, c = 2.0, 3.0, 1.5
    res = simulate(_scalar(a, b, c), None, 4.0, design="zero", dt=0.01,
                   reference={"s": 1.0})
    want = c * b / a * (1 - np.exp(-a * res.t))
    assert_allclose(res.y[:, 0], want, rtol=1e-9, atol=1e-9)
    # the zero observer gets the true reference: it tracks exactly, residual 0
    assert_allclose(res.residual[:, 0], 0.0, rtol=0, atol=1e-9)
    assert res.t[0] == 0.0 and res.t[-1] == 4.0 and res.t.size == 401


@pytest.mark.parametrize("t_a", [0.0, 0.5, 1.234])
def test_step_attack_on_reference_closed_form(t_a: float) -> None:
    a, b, c = 2.0, 3.0, 1.5
    att = Attack("s", "r", 0, "step", 0.8, start=t_a)
    res = simulate(_scalar(a, b, c), None, 4.0, design="zero", dt=0.01, attacks=[att])
    s = np.clip(res.t - t_a, 0.0, None)
    want = 0.8 * c * b / a * (1 - np.exp(-a * s))
    assert_allclose(res.y[:, 0], want, rtol=1e-9, atol=1e-9)
    assert_allclose(res.residual[:, 0], want, rtol=1e-9, atol=1e-9)  # y_hat stays 0
    assert t_a in res.t  # the breakpoint is on the grid


def test_state_and_measurement_attacks_closed_form() -> None:
    a, b, c = 2.0, 3.0, 1.5
    atts = [Attack("s", "x", 0, "pulse", 2.0, start=0.5, duration=1.0),
            Attack("s", "y", 0, "step", -0.4, start=2.0)]
    res = simulate(_scalar(a, b, c), None, 4.0, design="zero", dt=0.01, attacks=atts)
    t = res.t
    on = np.clip(t - 0.5, 0, 1.0)           # time the pulse has been on
    x = 2.0 / a * (1 - np.exp(-a * on)) * np.exp(-a * np.clip(t - 1.5, 0, None))
    y = c * x + np.where(t >= 2.0, -0.4, 0.0)
    assert_allclose(res.x[:, 0], x, rtol=1e-9, atol=1e-9)
    assert_allclose(res.y[:, 0], y, rtol=1e-9, atol=1e-9)


def test_ramp_attack_is_integrated_exactly() -> None:
    a, b, c, k, dt = 2.0, 3.0, 1.5, 0.7, 0.01
    res = simulate(_scalar(a, b, c), None, 4.0, design="zero", dt=dt,
                   attacks=[Attack("s", "x", 0, "ramp", k, start=1.0)])
    s = np.clip(res.t - 1.0, 0, None)
    x = k / a * s - k / a**2 * (1 - np.exp(-a * s))
    err = np.abs(res.x[:, 0] - x)
    # first-order hold (retro_lmi.timedomain.simulate.exact); a zero-order hold lagged by up to
    # k dt / a = 3.5e-3 here
    assert err.max() <= 1e-12


def test_reference_event_closed_form() -> None:
    a, b, c = 2.0, 3.0, 1.5
    res = simulate(_scalar(a, b, c), None, 4.0, design="zero", dt=0.01,
                   reference=[1.0], events=[set_reference({"s": -2.0}, 1.5)])
    t = res.t
    y15 = c * b / a * (1 - math.exp(-a * 1.5))
    ss2 = -2.0 * c * b / a
    want = np.where(t < 1.5, c * b / a * (1 - np.exp(-a * t)),
                    ss2 + (y15 - ss2) * np.exp(-a * (t - 1.5)))
    assert_allclose(res.y[:, 0], want, rtol=1e-9, atol=1e-9)


def test_horizon_not_a_multiple_of_dt_closed_form() -> None:
    a, b, c = 2.0, 3.0, 1.5
    res = simulate(_scalar(a, b, c), None, 1.234, design="zero", dt=0.1,
                   attacks=[Attack("s", "r", 0, "step", 1.0, start=0.55)])
    assert_allclose(res.t, list(np.round(np.arange(13) * 0.1, 12)[:6]) + [0.55] + list(
        np.round(np.arange(6, 13) * 0.1, 12)) + [1.234], rtol=0, atol=1e-12)
    want = c * b / a * (1 - np.exp(-a * np.clip(res.t - 0.55, 0, None)))
    assert_allclose(res.y[:, 0], want, rtol=1e-9, atol=1e-9)


def test_measurement_noise_per_subsystem_is_seeded() -> None:
    s = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]]) for k in ("a", "b", "c")]
    net = Network(s, {("a", "b"): [[0.3]], ("b", "a"): [[0.3]], ("b", "c"): [[0.3]],
                      ("c", "b"): [[0.3]]})
    sim = Simulator(net, design="zero", dt=0.01)
    x0 = np.array([1.0, -1.0, 0.5])
    r1 = sim.run(50.0, noise={"y": {"b": 0.1}}, seed=5, x0=x0, x_hat0=x0)
    r2 = sim.run(50.0, noise={"y": {"b": 0.1}}, seed=5, x0=x0, x_hat0=x0)
    r3 = sim.run(50.0, noise={"y": {"b": 0.1}}, seed=6, x0=x0, x_hat0=x0)
    assert_allclose(r1.residual, r2.residual, rtol=0, atol=0)
    assert not np.allclose(r1.residual, r3.residual)
    # the zero observer ignores y: the residual is the noise on b alone
    assert_allclose(r1.residual[:, [0, 2]], 0.0, rtol=0, atol=1e-12)
    assert np.std(r1.residual[:, 1]) == pytest.approx(0.1, rel=0.05)
    assert abs(np.mean(r1.residual[:, 1])) < 0.01
    # state noise moves the plant but not the zero observer
    r4 = sim.run(5.0, noise={"x": 0.2}, seed=1, x0=x0, x_hat0=x0)
    assert np.abs(r4.x - r4.x_hat).max() > 1e-2


def test_reference_events_accumulate() -> None:
    s = [Subsystem(k, [[-1.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]]) for k in ("a", "b")]
    res = simulate(Network(s), None, 10.0, design="zero", dt=0.01,
                   events=[set_reference({"a": 1.0}, 1.0), set_reference({"b": 1.0}, 2.0)])
    # a's reference stays 1 from t = 1 on: y_a(10) = 1 - exp(-9)
    assert_allclose(res.y[-1], [1 - math.exp(-9.0), 1 - math.exp(-8.0)], rtol=1e-9,
                    atol=1e-9)


# ================================================================= DC gain gamma
def test_dc_gain_scalar_zero_design_equals_plant_dc_gain() -> None:
    a, b, c = 2.0, 3.0, 1.5
    sim = Simulator(_scalar(a, b, c), design="zero", dt=0.01)
    cases = {"r": c * b / a, "x": c / a, "y": 1.0}
    for ch, want in cases.items():
        att = Attack("s", ch, 0, "step", 2.0, start=0.5)
        gamma = residual_dc_gain(sim, att)["s"]
        assert_allclose(gamma, [want], rtol=1e-12, atol=0)
        res = sim.run(12.0, attacks=[att])
        # steady state of the residual is amplitude * gamma
        assert_allclose(res.residual[-1], 2.0 * gamma, rtol=1e-6, atol=0)


def _two_subsystems() -> tuple[list[tuple[str, Mats]], dict, dict[str, np.ndarray]]:
    g = np.random.default_rng(11)
    subs = []
    for sid in ("s1", "s2"):
        A = np.array([[-1.0, 0.6], [-0.6, -1.2]]) + 0.1 * g.standard_normal((2, 2))
        subs.append((sid, {"A": A, "L": g.standard_normal((2, 1)),
                           "W": g.standard_normal((1, 2)),
                           "C": np.array([[1.0, 0.3]]), "B": g.standard_normal((2, 1)),
                           "Z": np.array([[0.25]]), "U": np.array([[0.3]]),
                           "E": np.array([[0.2]]), "D": np.array([[0.1]])}))
    cpl = {("s1", "s2"): [[0.4]], ("s2", "s1"): [[-0.3]]}
    gains = {"s1": np.array([[-2.0], [-0.5]]), "s2": np.array([[-1.5], [0.4]])}
    return subs, cpl, gains


@pytest.mark.parametrize("design", ["conventional", "retrofit", "zero"])
def test_dc_gain_two_subsystems_against_own_equilibrium(design: str) -> None:
    subs, cpl, gains = _two_subsystems()
    net = _subs_to_network(subs, cpl)
    if design == "zero":
        gains = {k: np.zeros_like(v) for k, v in gains.items()}
    kind = "retrofit" if design == "retrofit" else "eq2"
    ref = RefModel(subs, cpl, gains, kind)
    sim = Simulator(net, gains, design=design, dt=0.01)
    for sid, ch in itertools.product(("s1", "s2"), "xwyr"):
        n_comp = {"x": 2, "w": 1, "y": 1, "r": 1}[ch]
        for k in range(n_comp):
            col = {"s1": 0, "s2": n_comp}[sid] + k
            want = ref.equilibrium_residual(ch, col)
            got = residual_dc_gain(sim, Attack(sid, ch, k, "step"))
            assert_allclose(np.concatenate([got["s1"], got["s2"]]), want, rtol=1e-9,
                            atol=1e-12)


@pytest.mark.parametrize("design", ["conventional", "retrofit"])
def test_residual_steady_state_equals_gamma_two_subsystems(design: str) -> None:
    subs, cpl, gains = _two_subsystems()
    net = _subs_to_network(subs, cpl)
    sim = Simulator(net, gains, design=design, dt=0.02)
    att = Attack("s2", "r", 0, "step", 1.7, start=1.0)
    gamma = residual_dc_gain(sim, att)
    want = RefModel(subs, cpl, gains, "retrofit" if design == "retrofit" else "eq2"
                    ).equilibrium_residual("r", 1)
    assert_allclose(np.concatenate([gamma["s1"], gamma["s2"]]), want, rtol=1e-9, atol=1e-12)
    res = sim.run(40.0, attacks=[att])
    for sid in ("s1", "s2"):
        assert_allclose(res.residual_of(sid)[-1], 1.7 * gamma[sid], rtol=1e-6, atol=1e-12)


def test_dc_gain_refuses_unstable_joint_system() -> None:
    subs, cpl = _triangle()
    net = _subs_to_network(subs, cpl)
    sim = Simulator(net, {k: [[2.0]] for k in net.ids}, design="conventional")
    att = Attack("s1", "r", 0, "step")
    assert np.all(np.isfinite(residual_dc_gain(sim, att)["s1"]))
    with pytest.raises(BadInputError, match=r"not stable on this topology"):
        residual_dc_gain(sim, att, connected=["s1", "s2"])


# ============================================= exact discretisation vs solve_ivp
def _reference_run(model: RefModel, t_grid: np.ndarray, t_end: float, z0: np.ndarray,
                   r0: np.ndarray, attacks: list[Attack], conn_events: list[tuple],
                   ref_events: list[tuple], ids_index: dict[str, int]
                   ) -> dict[str, np.ndarray]:
    """Integrate piecewise between breakpoints; outputs right-continuous."""
    off = model.off
    size = {"x": "n", "w": "q", "y": "l", "r": "m"}

    def inputs(t: float) -> tuple[np.ndarray, dict[str, np.ndarray], set[str]]:
        r = r0.copy()
        for te, vals in ref_events:
            if t >= te:
                for sid, v in vals.items():
                    k = ids_index[sid]
                    r[off["m"][k]:off["m"][k + 1]] = v
        att = {ch: np.zeros(off[size[ch]][-1]) for ch in "xwyr"}
        for a in attacks:
            att[a.channel][off[size[a.channel]][ids_index[a.subsystem]] + a.index] += \
                _attack_value(a, t)
        conn = set(model.ids)
        for te, kind, sids in conn_events:
            if t >= te:
                conn = conn - set(sids) if kind == "disconnect" else conn | set(sids)
        return r, att, conn

    bps = {0.0, t_end}
    for a in attacks:
        bps.add(a.start)
        if a.kind == "pulse":
            bps.add(a.start + a.duration)
        if a.kind == "array":
            bps.update(a.start + x for x in a.times)
    bps.update(e[0] for e in conn_events)
    bps.update(e[0] for e in ref_events)
    bps_sorted = sorted(b for b in bps if b <= t_end)
    Z = np.zeros((t_grid.size, z0.size))
    z = z0.copy()
    Z[0] = z
    for t0, t1 in itertools.pairwise(bps_sorted):
        r, att, conn = inputs(0.5 * (t0 + t1))
        mask = (t_grid > t0 + 1e-12) & (t_grid <= t1 + 1e-12)
        t_eval = t_grid[mask]
        assert abs(t_eval[-1] - t1) < 1e-12   # every breakpoint is a grid point
        sol = solve_ivp(lambda _t, zz, r=r, att=att, conn=conn: model.rhs(zz, r, att, conn),
                        (t0, t1), z, method="DOP853", rtol=1e-10, atol=1e-10,
                        t_eval=np.clip(t_eval, t0, t1))
        assert sol.success, sol.message
        Z[mask] = sol.y[:, :int(mask.sum())].T
        z = sol.y[:, -1]
    out: dict[str, list] = {k: [] for k in ("y", "y_hat", "residual", "w", "w_hat")}
    for k, t in enumerate(t_grid):
        r, att, conn = inputs(float(t))
        s = model.signals(Z[k], r, att, conn)
        for key in out:
            out[key].append(s[key])
    res = {key: np.array(v) for key, v in out.items()}
    res["z"] = Z
    return res


@pytest.mark.parametrize("design", ["retrofit", "conventional", "zero"])
def test_exact_discretisation_matches_solve_ivp(design: str) -> None:
    subs, cpl = _algebraic_model()
    net = _subs_to_network(subs, cpl)
    assert net.has_algebraic_loops
    gains = retrofit_design(net).gains
    if design == "zero":
        gains = {k: np.zeros_like(v) for k, v in gains.items()}
    kind = "retrofit" if design == "retrofit" else "eq2"
    model = RefModel(subs, cpl, gains, kind)
    # breakpoints exactly representable (see the xfail tests on rounded breakpoints)
    attacks = [
        Attack("s1", "r", 0, "step", 0.8, start=0.3),
        Attack("s2", "x", 0, "pulse", -1.5, start=0.75, duration=0.5),
        Attack("s3", "w", 0, "step", 0.6, start=1.125),
        Attack("s2", "y", 1, "pulse", 0.9, start=2.0, duration=0.25),
        Attack("s3", "r", 1, "array", start=0.5, times=(0.0, 0.375, 1.0),
               values=(1.0, -0.5, 2.0)),
    ]
    events = [disconnect(["s2"], 1.5), set_reference({"s3": [0.2, -0.1]}, 1.8),
              reconnect(["s2"], 2.6), disconnect(["s1", "s3"], 3.1)]
    g = np.random.default_rng(3)
    x0 = g.standard_normal(model.n)
    xh0 = x0 + g.standard_normal(model.n)
    r0 = np.array([0.5, -1.0, 0.3, 0.7])
    t_end, dt = 4.0, 0.05
    res = Simulator(net, gains, design=design, dt=dt).run(
        t_end, reference=r0, attacks=attacks, events=events, x0=x0, x_hat0=xh0)
    # the grid: uniform plus every breakpoint
    for tb in (0.3, 0.75, 1.25, 1.125, 1.5, 1.8, 2.0, 2.25, 2.6, 3.1, 0.875):
        assert np.any(np.abs(res.t - tb) < 1e-12), tb
    ref = _reference_run(
        model, res.t, t_end, np.concatenate([x0, xh0] + ([np.zeros(model.n)]
                                                          if kind == "retrofit" else [])),
        r0, attacks,
        [(1.5, "disconnect", ["s2"]), (2.6, "reconnect", ["s2"]),
         (3.1, "disconnect", ["s1", "s3"])],
        [(1.8, {"s3": [0.2, -0.1]})], {sid: k for k, sid in enumerate(model.ids)})
    n = model.n
    assert_allclose(res.x, ref["z"][:, :n], rtol=1e-6, atol=1e-6)
    assert_allclose(res.x_hat, ref["z"][:, n:2 * n], rtol=1e-6, atol=1e-6)
    if kind == "retrofit":
        assert res.chi is not None
        assert_allclose(res.chi, ref["z"][:, 2 * n:], rtol=1e-6, atol=1e-6)
    else:
        assert res.chi is None
    for key in ("y", "y_hat", "residual", "w", "w_hat"):
        assert_allclose(getattr(res, key), ref[key], rtol=1e-6, atol=1e-6, err_msg=key)
    assert res.topology == [(0.0, ("s1", "s2", "s3")), (1.5, ("s1", "s3")),
                            (2.6, ("s1", "s2", "s3")), (3.1, ("s2",))]
    # the attacks actually moved things (the comparison is not trivially about zeros)
    assert np.abs(ref["residual"]).max() > 0.1


def _scalar_state_attack_error(att: Attack) -> float:
    """Largest deviation of x' = -2 x + a(t) from its closed form (one pulse or step)."""
    net = Network([Subsystem("s", [[-2.0]], [[0.0]], [[0.0]], [[1.0]], B=[[1.0]])])
    res = simulate(net, None, 2.0, design="zero", dt=0.01, attacks=[att])
    t_on = att.start
    t_off = att.start + att.duration if att.kind == "pulse" else math.inf
    on = np.clip(np.minimum(res.t, t_off) - t_on, 0.0, None)
    want = att.amplitude / 2.0 * (1 - np.exp(-2.0 * on)) * np.exp(
        -2.0 * np.clip(res.t - t_off, 0.0, None))
    return float(np.abs(res.x[:, 0] - want).max())


def test_pulse_with_representable_end_is_exact() -> None:
    assert _scalar_state_attack_error(
        Attack("s", "x", 0, "pulse", 1.0, start=0.75, duration=0.5)) < 1e-12


def test_pulse_end_is_exact_for_decimal_times() -> None:
    assert _scalar_state_attack_error(
        Attack("s", "x", 0, "pulse", 1.0, start=0.7, duration=0.45)) < 1e-9


def test_step_start_is_exact_for_unrounded_times() -> None:
    assert _scalar_state_attack_error(Attack("s", "x", 0, "step", 1.0, start=1 / 3)) < 1e-9


# ====================================== residual decay and instability after events
@functools.cache
def _assumption1_networks() -> list[Network]:
    nets = []
    for graph, algebraic in ((nx.path_graph(4), 0.0), (nx.star_graph(3), 0.0),
                             (nx.cycle_graph(4), 0.25)):
        for seed in range(200):
            net = random_network(graph, order=2, coupling=0.6, algebraic=algebraic,
                                 seed=seed)
            rep = check_brute_force(net)
            if rep.holds and rep.worst_abscissa < -0.3:
                nets.append(net)
                break
        else:  # pragma: no cover - the seeds above are enough
            raise AssertionError("no random network satisfying Assumption 1 found")
    return nets


PATTERNS = [
    [disconnect(["s2"], 2.0)],
    [disconnect(["s1", "s3"], 2.0)],
    [disconnect(["s2"], 1.0), reconnect(["s2"], 4.0)],
    [disconnect(["s1"], 1.0), disconnect(["s4"], 3.0), reconnect(["s1"], 5.0)],
]


@pytest.mark.parametrize("net_index", [0, 1, 2])
def test_retrofit_residual_decays_after_any_disconnection(net_index: int) -> None:
    net = _assumption1_networks()[net_index]
    gains = retrofit_design(net).gains
    vr = verify_gains(net, gains, designs=("retrofit",))
    assert vr["retrofit"].stable_everywhere
    sim = Simulator(net, gains, design="retrofit", dt=0.05)
    g = np.random.default_rng(net_index)
    n = net.dims["n"]
    for events in PATTERNS:
        x0 = g.standard_normal(n)
        xh0 = x0 + g.standard_normal(n)
        res = sim.run(80.0, events=events, x0=x0, x_hat0=xh0)
        mag = np.abs(res.residual).max(axis=1)
        peak = mag.max()
        assert peak > 1e-2
        assert mag[-1] < 1e-6 * peak, (events, mag[-1], peak)
        # exponential: the envelope keeps shrinking after the last event
        last = max(e.time for e in events)
        env = [mag[(res.t >= t0) & (res.t < t0 + 10)].max() for t0 in (last + 10, 40, 60)]
        assert env[0] > env[1] > env[2]
        assert len(res.topology) == 1 + len({e.time for e in events})


def test_conventional_gains_unstable_on_subnetwork_grow_after_disconnection() -> None:
    subs, cpl = _triangle()
    net = _subs_to_network(subs, cpl)
    gains = {k: np.array([[2.0]]) for k in net.ids}
    rep = verify_gains(net, gains)
    conv = rep["conventional"]
    assert conv.full_abscissa < 0
    assert conv.smallest_unstable == ["s1", "s2"]
    assert_allclose(conv.worst_abscissa, 1.0, rtol=1e-9, atol=1e-9)
    assert rep["retrofit"].stable_everywhere
    # the eq. 2 error matrix on {s1, s2}: [[-1, 2], [2, -1]], eigenvalue +1
    ev = np.linalg.eigvals(np.array([[-3.0, 2.0], [2.0, -3.0]]) + 2.0 * np.eye(2))
    assert_allclose(np.sort(ev.real), [-3.0, 1.0], rtol=0, atol=1e-12)

    x0, xh0 = np.zeros(3), np.array([1.0, 1.0, 1.0])
    events = [disconnect(["s3"], 1.0)]
    conv_res = simulate(net, gains, 8.0, design="conventional", dt=0.01, events=events,
                        x0=x0, x_hat0=xh0)
    win = (conv_res.t >= 3.0) & (conv_res.t <= 8.0)
    for sid in ("s1", "s2"):
        slope = np.polyfit(conv_res.t[win], np.log(np.abs(conv_res.residual_of(sid)[win, 0])),
                           1)[0]
        assert abs(slope - 1.0) < 0.05, (sid, slope)
    r3, r8 = (abs(conv_res.residual_of("s1")[np.argmin(abs(conv_res.t - tt)), 0])
              for tt in (3.0, 8.0))
    assert math.exp(5 * 0.95) < r8 / r3 < math.exp(5 * 1.05)
    # same gains in the retrofit observer decay
    ret = simulate(net, gains, 30.0, design="retrofit", dt=0.01, events=events, x0=x0,
                   x_hat0=xh0)
    mag = np.abs(ret.residual).max(axis=1)
    assert mag[-1] < 1e-6 * mag.max()
    # slowest retrofit error mode on {s1, s2}: -1 (spec A_cl = {-1, -5}, A_i + H_i C_i = -1)
    w1, w2 = (mag[(ret.t >= a) & (ret.t < a + 10)].max() for a in (10.0, 20.0))
    assert w2 < math.exp(-8.0) * w1


# ========================================================= bad input, clear errors
@pytest.fixture(scope="module")
def sim3() -> Simulator:
    subs, cpl = _triangle()
    net = _subs_to_network(subs, cpl)
    return Simulator(net, {k: np.array([[-1.0]]) for k in net.ids}, design="retrofit",
                     dt=0.01)


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"attacks": [Attack("s9", "y", 0, "step")]}, r"unknown subsystem id 's9'"),
    ({"attacks": [Attack("s1", "y", 1, "step")]},
     r"channel y of 's1' has 1 component\(s\), index 1 is out of range"),
    ({"attacks": [Attack("s1", "x", 0, "step", start=2.0)]},
     r"start time 2 is outside the horizon \[0, 2\)"),
    ({"attacks": [Attack("s1", "x", 0, "step", start=7.5)]}, r"outside the horizon"),
    ({"events": [disconnect(["s7"], 1.0)]},
     r"disconnect event at t = 1: unknown subsystem id 's7'; known ids: s1, s2, s3"),
    ({"events": [reconnect(["s7"], 1.0)]}, r"unknown subsystem id 's7'"),
    ({"events": [set_reference({"s7": 1.0}, 1.0)]}, r"unknown subsystem id 's7'"),
    ({"events": [disconnect(["s1"], 0.5), disconnect(["s1"], 1.0)]},
     r"overlapping events: 's1' is disconnected at t = 1 but is not connected then"),
    ({"events": [disconnect(["s1"], 1.0), disconnect(["s1", "s2"], 1.0)]},
     r"overlapping events: 's1' is disconnected"),
    ({"events": [reconnect(["s2"], 1.0)]},
     r"overlapping events: 's2' is reconnected at t = 1 but is connected then"),
    ({"events": [disconnect(["s2"], 0.5), reconnect(["s2"], 1.0),
                 reconnect(["s2"], 1.5)]}, r"'s2' is reconnected at t = 1.5"),
    ({"events": [disconnect(["s2"], 2.0)]}, r"disconnect event at t = 2 is outside the "
                                            r"horizon \[0, 2\)"),
    ({"events": [disconnect([], 1.0)]}, r"disconnect event at t = 1 names no subsystem"),
    ({"events": [set_reference({"s1": [1.0, 2.0]}, 1.0)]},
     r"reference of 's1': expected 1 value\(s\)"),
    ({"events": [set_reference({"s1": math.nan}, 1.0)]}, r"reference: values must be "
                                                         r"finite"),
    ({"reference": [1.0, math.nan, 0.0]}, r"reference: values must be finite"),
    ({"reference": {"s2": math.inf}}, r"reference: values must be finite"),
    ({"reference": [1.0, 2.0]}, r"reference: expected 3 values"),
    ({"reference": {"s9": 1.0}}, r"reference for unknown subsystem id 's9'"),
    ({"x0": [0.0, math.nan, 0.0]}, r"x0: values must be finite \(found NaN or inf\)"),
    ({"x_hat0": [math.inf, 0.0, 0.0]}, r"x_hat0: values must be finite"),
    ({"x0": [0.0, 0.0]}, r"x0: expected 3 values"),
    ({"noise": {"v": 0.1}}, r"noise keys \['v'\]: use 'y' and 'x'"),
    ({"noise": {"y": -0.1}}, r"noise standard deviations must be finite and >= 0"),
    ({"noise": {"y": math.nan}}, r"noise standard deviations must be finite"),
    ({"noise": {"x": {"s9": 0.1}}}, r"noise for unknown subsystem id 's9'"),
    ({"restore_after": 0.0}, r"restore_after == 0.0, must be > 0"),
    ({"restore_after": math.nan}, r"restore_after == nan, must be > 0"),
    ({"seed": -1}, r"seed == -1, must be an integer >= 0 or None"),
])
def test_run_rejects_bad_input(sim3: Simulator, kwargs: dict, match: str) -> None:
    with pytest.raises(InvalidOptionError, match=match):
        sim3.run(2.0, **kwargs)


@pytest.mark.parametrize("t_end", [0.0, -1.0, math.nan, math.inf])
def test_run_rejects_bad_horizon(sim3: Simulator, t_end: float) -> None:
    with pytest.raises(InvalidOptionError, match=r"t_end == .*, must be a finite number > 0"):
        sim3.run(t_end)


@pytest.mark.parametrize(("make", "match"), [
    (lambda: disconnect(["s1"], -0.5), r"disconnect event at t = -0.5: negative time"),
    (lambda: reconnect(["s1"], -1.0), r"reconnect event at t = -1: negative time"),
    (lambda: set_reference({"s1": 1.0}, -2.0), r"reference event at t = -2: negative time"),
    (lambda: disconnect(["s1"], math.nan), r"time nan must be a finite number"),
    (lambda: Event(1.0, "remove", ("s1",)), r"event kind 'remove': use disconnect, "
                                            r"reconnect or reference"),
    (lambda: Event("1", "disconnect", ("s1",)), r"time '1' must be a finite number"),
])
def test_events_reject_bad_values(make: Any, match: str) -> None:
    with pytest.raises(InvalidOptionError, match=match):
        make()


def test_array_attack_with_nan_is_rejected_before_simulating() -> None:
    with pytest.raises(InvalidOptionError, match=r"^attack s1:x\[0\]:array:2 samples@0: "
                       r"values\[1\] = nan is not finite"):
        Attack("s1", "x", 0, "array", times=(0.0, 1.0), values=(1.0, math.nan))


def test_run_rejects_non_events(sim3: Simulator) -> None:
    with pytest.raises(TypeError, match=r"events must be Event objects, got tuple"):
        sim3.run(2.0, events=[(1.0, "disconnect", ("s1",))])


def test_simulator_rejects_bad_construction() -> None:
    subs, cpl = _triangle()
    net = _subs_to_network(subs, cpl)
    with pytest.raises(InvalidOptionError, match=r"design 'kalman': use retrofit"):
        Simulator(net, design="kalman")
    with pytest.raises(InvalidOptionError, match=r"design 'retrofit' needs gains"):
        Simulator(net)
    for dt in (0.0, -0.1, math.nan, math.inf):
        with pytest.raises(InvalidOptionError, match=r"dt == .*, must be a finite number > 0"):
            Simulator(net, design="zero", dt=dt)
    with pytest.raises(InvalidOptionError, match=r"dt == 1e-09 is below 1e-07 s"):
        Simulator(net, design="zero", dt=1e-9)
    with pytest.raises(FormatError, match=r"missing gains for subsystem\(s\) s3"):
        Simulator(net, {"s1": [[1.0]], "s2": [[1.0]]}, design="conventional")
    with pytest.raises(DimensionError, match=r"'s2', key 'gains': expected shape \(1, 1\)"):
        Simulator(net, {"s1": [[1.0]], "s2": [[1.0, 2.0]], "s3": [[1.0]]})


def test_events_out_of_order_are_sorted(sim3: Simulator) -> None:
    res = sim3.run(3.0, events=[reconnect(["s2"], 2.0), disconnect(["s2"], 1.0)],
                   x_hat0=[1.0, 0.0, 0.0])
    assert res.topology == [(0.0, ("s1", "s2", "s3")), (1.0, ("s1", "s3")),
                            (2.0, ("s1", "s2", "s3"))]


# ============================================================== export and files
@pytest.fixture(scope="module")
def result() -> SimulationResult:
    subs, cpl = _algebraic_model()
    net = _subs_to_network(subs, cpl)
    sim = Simulator(net, retrofit_design(net).gains, design="retrofit", dt=0.05)
    return sim.run(2.0, attacks=[Attack("s1", "r", 0, "step", 1.0, start=0.5)],
                   events=[disconnect(["s2"], 1.0)], x_hat0=np.ones(5))


def _names(result: SimulationResult, key: str) -> list[str]:
    # by hand from the sizes in _algebraic_model: n = 2, 1, 2 and l = 1, 2, 1
    n = {"s1": 2, "s2": 1, "s3": 2}
    l_ = {"s1": 1, "s2": 2, "s3": 1}
    sizes = n if key in ("x", "x_hat") else l_
    return [f"{key}[{sid}][{j}]" for sid in ("s1", "s2", "s3") for j in range(sizes[sid])]


def test_to_npz_round_trip(result: SimulationResult, tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    path = result.to_npz(tmp_path / "sub" / "run.npz")
    assert path == tmp_path / "sub" / "run.npz" and path.is_file()
    with np.load(path) as data:
        for key in ("t", "x", "x_hat", "chi", "y", "y_hat", "residual", "w", "w_hat"):
            assert_allclose(data[key], getattr(result, key), rtol=0, atol=0, err_msg=key)
        assert data["ids"].tolist() == ["s1", "s2", "s3"]
        assert data["topology_times"].tolist() == [0.0, 1.0]
        assert data["topology_connected"].tolist() == ["s1,s2,s3", "s1,s3"]
        assert data["alarm_ids"].size == 0 and data["alarm_times"].size == 0
        assert data["names_y"].tolist() == _names(result, "y")
        assert data["names_x"].tolist() == _names(result, "x")
    assert sorted(os.listdir(path.parent)) == ["run.npz"]   # no temporary file left


def test_to_csv_header_and_columns(result: SimulationResult, tmp_path: Path) -> None:
    path = result.to_csv(tmp_path / "run.csv")
    header = path.read_text(encoding="utf-8").splitlines()[0].split(",")
    want = (["t"] + _names(result, "y") + _names(result, "y_hat")
            + _names(result, "residual") + _names(result, "x") + _names(result, "x_hat"))
    assert header == want
    data = np.loadtxt(path, delimiter=",", skiprows=1)
    assert data.shape == (result.t.size, len(want))
    assert_allclose(data[:, 0], result.t, rtol=1e-15, atol=0)
    assert_allclose(data[:, 1:5], result.y, rtol=1e-15, atol=1e-300)
    assert_allclose(data[:, 9:13], result.residual, rtol=1e-15, atol=1e-300)
    assert_allclose(data[:, -5:], result.x_hat, rtol=1e-15, atol=1e-300)
    assert sorted(os.listdir(tmp_path)) == ["run.csv"]


def test_to_dataframe_columns(result: SimulationResult) -> None:
    pd = pytest.importorskip("pandas")
    df = result.to_dataframe()
    assert isinstance(df, pd.DataFrame)
    assert list(df.columns) == (["t"] + _names(result, "y") + _names(result, "y_hat")
                                + _names(result, "residual") + _names(result, "x")
                                + _names(result, "x_hat"))
    assert len(df) == result.t.size
    assert_allclose(df["residual[s2][1]"].to_numpy(), result.residual[:, 2], rtol=0, atol=0)
    assert_allclose(df["x_hat[s3][0]"].to_numpy(), result.x_hat[:, 3], rtol=0, atol=0)


def test_residual_of_and_output_of(result: SimulationResult) -> None:
    assert_allclose(result.residual_of("s2"), result.residual[:, 1:3], rtol=0, atol=0)
    assert_allclose(result.output_of("s3"), result.y[:, 3:4], rtol=0, atol=0)
    assert_allclose(result.residual, result.y - result.y_hat, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize(("method", "writer", "suffix"), [
    ("to_npz", "savez_compressed", ".npz"), ("to_csv", "savetxt", ".csv")])
def test_failed_export_keeps_the_old_file(result: SimulationResult, tmp_path: Path,
                                          monkeypatch: pytest.MonkeyPatch, method: str,
                                          writer: str, suffix: str) -> None:
    target = tmp_path / f"run{suffix}"
    target.write_bytes(b"old contents")

    def broken(path: Any, *args: Any, **kwargs: Any) -> None:
        Path(path).write_bytes(b"half")
        raise OSError("disk full")

    monkeypatch.setattr(np, writer, broken)
    with pytest.raises(OSError, match="disk full"):
        getattr(result, method)(target)
    assert target.read_bytes() == b"old contents"
    assert sorted(os.listdir(tmp_path)) == [target.name]


@pytest.mark.parametrize("method", ["to_npz", "to_csv"])
def test_export_to_a_missing_folder_is_an_error(result: SimulationResult, tmp_path: Path,
                                                method: str) -> None:
    # the folder used to be created silently, so a mistyped path "succeeded"
    target = tmp_path / "typo" / f"run.{method[3:]}"
    with pytest.raises(FileNotFoundError, match=r"cannot write .*typo.*folder .*typo "
                                                r"does not exist"):
        getattr(result, method)(target)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize(("method", "writer", "suffix"), [
    ("to_npz", "savez_compressed", ".npz"), ("to_csv", "savetxt", ".csv")])
def test_export_errors_name_the_target_and_bugs_pass_unchanged(
        result: SimulationResult, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
        method: str, writer: str, suffix: str) -> None:
    target = tmp_path / f"run{suffix}"

    def full(path: Any, *args: Any, **kwargs: Any) -> None:
        raise OSError(28, "No space left on device", str(path))

    monkeypatch.setattr(np, writer, full)
    with pytest.raises(OSError) as info:
        getattr(result, method)(target)
    assert str(info.value) == f"cannot write {target}: No space left on device"
    assert info.value.errno == 28 and ".tmp" not in str(info.value)

    def buggy(path: Any, *args: Any, **kwargs: Any) -> None:
        Path(path).write_bytes(b"half")
        raise IndexError("a bug in the writer")

    monkeypatch.setattr(np, writer, buggy)
    with pytest.raises(IndexError, match="a bug in the writer"):   # not turned into
        getattr(result, method)(target)                            # an OSError
    assert list(tmp_path.iterdir()) == []


def test_export_keeps_the_mode_of_an_existing_file(result: SimulationResult,
                                                   tmp_path: Path) -> None:
    target = tmp_path / "run.npz"
    target.write_bytes(b"old")
    target.chmod(0o640)
    result.to_npz(target)
    assert target.stat().st_mode & 0o777 == 0o640
    fresh = result.to_csv(tmp_path / "new.csv")
    umask = os.umask(0)
    os.umask(umask)
    assert fresh.stat().st_mode & 0o777 == 0o666 & ~umask    # not mkstemp's 0o600


# ============================================================== resource guard
def test_run_refuses_a_trajectory_over_the_limit_before_allocating() -> None:
    """``dt = 1e-7`` over 1000 s: 1e10 steps. Refused at once with the estimate (at
    least steps x states x 8 bytes), not a MemoryError after allocating."""
    import time

    net = radial_feeder(6)
    sim = Simulator(net, design="zero", dt=1e-7)
    start = time.process_time()
    with pytest.raises(InvalidOptionError) as info:
        sim.run(1000.0)
    assert time.process_time() - start < 5.0
    msg = str(info.value)
    m = re.search(r"would need ~([\d,.]+) GiB for the trajectory \(steps x states; limit "
                  r"MAX_TRAJECTORY_BYTES = 2 GiB\); increase dt or shorten t_end", msg)
    assert m, msg
    states = 2 * net.dims["n"]                       # plant + eq. 2 observer
    assert float(m[1].replace(",", "")) >= 1e10 * states * 8 / 2**30


def test_trajectory_size_bounds_the_memory_a_run_allocates(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """tracemalloc sees numpy's allocations: the peak of a run (cold caches: the
    discretisations are computed inside) stays within the estimate, and the guard's
    limit is exact: a run of exactly the estimate passes, one byte less is refused."""
    import tracemalloc

    import retro_lmi.timedomain.simulate as simulate_mod
    from retro_lmi.timedomain.simulate import trajectory_size

    net = radial_feeder(4)
    sim = Simulator(net, retrofit_design(net).gains, design="retrofit", dt=1e-3)
    att = [Attack("s2", "r", 0, "step", 1.0, start=3.3)]
    kw: dict[str, Any] = {"attacks": att, "noise": {"y": 0.01}, "events":
                          [disconnect(["s3"], 10.0)]}
    size = trajectory_size(net, 20.0, 1e-3, design="retrofit", **kw)
    tracemalloc.start()
    try:
        res = sim.run(20.0, seed=1, **kw)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert res.t.size <= size.steps
    assert peak <= size.nbytes, (peak, size.nbytes)
    monkeypatch.setattr(simulate_mod, "MAX_TRAJECTORY_BYTES", size.nbytes)
    sim.run(20.0, **kw)
    monkeypatch.setattr(simulate_mod, "MAX_TRAJECTORY_BYTES", size.nbytes - 1)
    with pytest.raises(InvalidOptionError, match=r"increase dt or shorten t_end"):
        sim.run(20.0, **kw)


def _merge_times_reference(grid: np.ndarray, extra: list[float], t_end: float
                           ) -> np.ndarray:
    """The former sequential merge (kept here as the reference)."""
    pts = np.concatenate([grid, np.asarray(extra, dtype=float)])
    prio = np.concatenate([np.ones(grid.size), np.zeros(len(extra))])
    order = np.lexsort((prio, pts))
    pts = pts[order]
    keep = [0]
    for k in range(1, pts.size):
        if pts[k] - pts[keep[-1]] > 1e-9:
            keep.append(k)
        elif prio[order[k]] == 0 and prio[order[keep[-1]]] == 1:
            keep[-1] = k
    out = pts[keep]
    return out[out <= t_end + 1e-12]


@pytest.mark.parametrize("seed", range(6))
def test_merge_times_equals_the_sequential_merge(seed: int) -> None:
    from retro_lmi.timedomain.simulate import _merge_times

    g = np.random.default_rng(seed)
    dt, t_end = 0.01, 3.0
    grid = np.arange(301) * dt
    extra = list(g.uniform(0, t_end, 5))
    extra += [float(grid[k]) + d for k, d in zip(g.integers(1, 300, 6),
                                                 g.uniform(-8e-10, 8e-10, 6), strict=True)]
    extra += [extra[0] + 5e-10, 0.7 + 0.45]          # near-duplicates, a decimal sum
    got = _merge_times(grid, extra, t_end)
    assert_allclose(got, _merge_times_reference(grid, extra, t_end), rtol=0, atol=0)
    assert np.all(np.diff(got) > 1e-9)


# ========================================================================= plots
def test_plot_residuals_and_outputs_return_figures(result: SimulationResult,
                                                   tmp_path: Path) -> None:
    from matplotlib.figure import Figure

    from retro_lmi.plotting import plot_outputs, plot_residuals, save_figure

    fig = plot_residuals(result)
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    fig2 = plot_residuals(result, gamma={"s1": [1.0], "s2": [0.5, 0.5], "s3": [0.0]},
                          threshold=0.95, detections={"s1": 0.8, "s2": math.nan},
                          subsystems=["s1", "s2", "s3"], title="t")
    assert isinstance(fig2, Figure)
    own = Figure()
    ax = own.add_subplot()
    assert plot_residuals(result, ax=ax) is own
    own2 = Figure()
    axes = own2.subplots(1, 2)
    assert plot_outputs(result, ax=axes[1], transform=None) is own2
    out = plot_outputs(result, subsystems=["s1"], transform=lambda v: 2 * v)
    assert isinstance(out, Figure)
    line = out.axes[0].get_lines()[0]
    assert_allclose(line.get_ydata(), 2 * result.y[:, 0], rtol=0, atol=0)
    # the disconnection interval [1, 2] is shaded
    assert any(p.get_label().startswith("disconnected: s2") for p in out.axes[0].patches)
    written = save_figure(fig, tmp_path / "figs" / "res", formats=["png", ".svg"])
    assert written == [str(tmp_path / "figs" / "res.png"), str(tmp_path / "figs" / "res.svg")]
    assert (tmp_path / "figs" / "res.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_savefig_png_headless_without_mplbackend(tmp_path: Path) -> None:
    code = (
        "import sys, numpy as np\n"
        "from retro_lmi.generators import radial_feeder\n"
        "from retro_lmi.timedomain.simulate import simulate, disconnect\n"
        "from retro_lmi.plotting import plot_residuals, plot_outputs\n"
        "res = simulate(radial_feeder(3), None, 2.0, design='zero', x0=np.ones(6),\n"
        "               events=[disconnect(['s2'], 1.0)])\n"
        "plot_residuals(res).savefig(sys.argv[1] + '/r.png')\n"
        "plot_outputs(res).savefig(sys.argv[1] + '/o.png')\n"
    )
    env = {k: v for k, v in os.environ.items() if k not in ("MPLBACKEND", "DISPLAY",
                                                            "WAYLAND_DISPLAY")}
    env["MPLCONFIGDIR"] = str(tmp_path / "mplconfig")
    proc = subprocess.run([sys.executable, "-c", code, str(tmp_path)], env=env,
                          capture_output=True, text=True, timeout=120, check=False)
    assert proc.returncode == 0, proc.stderr
    for name in ("r.png", "o.png"):
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
