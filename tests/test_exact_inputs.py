"""Ramps and sines are integrated exactly (retro_lmi.timedomain.simulate.exact).

The reference is an independent integration: ``scipy.integrate.solve_ivp`` (DOP853,
rtol 1e-12) of the joint continuous-time system ``z' = F z + G u(t)`` with the attack
waveforms evaluated in continuous time, piece by piece between the breakpoints; and
closed forms on a scalar system. A second method, the held (zero-order) input of the
former simulator, is computed here to show that the coarse step would expose it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
import pytest
from numpy.testing import assert_allclose
from scipy.integrate import solve_ivp

from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import Attack, attack_column
from retro_lmi.timedomain.simulate import Simulator, disconnect, simulate, trajectory_size
from retro_lmi.timedomain.simulate.exact import (
    InputPlan,
    discretise_exact,
    input_plan,
    step_inputs,
)
from retro_lmi.timedomain.simulate.joint import JointMatrices, discretise, joint_matrices

DT = 0.1          # coarse: the hold of a ramp is off by ~ slope dt


def _net() -> Network:
    """Two coupled order-2 subsystems with every feedthrough (Z, E, D, U) present."""
    s1 = Subsystem("s1", [[-1.0, 2.0], [-2.0, -1.5]], [[0.5], [1.0]], [[1.0, 0.3]],
                   [[1.0, -0.4]], B=[[0.0], [1.0]], Z=[[0.2]], U=[[0.1]], E=[[0.3]],
                   D=[[0.2]])
    s2 = Subsystem("s2", [[-0.8, 1.0], [-1.0, -2.0]], [[1.0], [0.2]], [[0.4, 1.0]],
                   [[0.5, 1.0]], B=[[1.0], [0.5]], Z=[[-0.1]], E=[[0.1]], D=[[0.3]])
    return Network([s1, s2], {("s1", "s2"): [[0.6]], ("s2", "s1"): [[-0.5]]})


GAINS = {"s1": np.array([[-1.0], [0.5]]), "s2": np.array([[-0.7], [-0.2]])}


def _input_index(net: Network, a: Attack) -> int:
    d = net.dims
    m, n, q = d["m"], d["n"], d["q"]
    base = {"r": m, "x": 2 * m, "w": 2 * m + n, "y": 2 * m + n + q}[a.channel]
    return base + attack_column(net, a)


def _wave(a: Attack, t: float) -> float:
    """The waveforms of retro_lmi.timedomain.attacks, written out here (right-continuous)."""
    s = t - a.start
    if s < 0:
        return 0.0
    if a.kind == "step":
        return a.amplitude
    if a.kind == "ramp":
        return a.amplitude * s
    if a.kind == "sin":
        return a.amplitude * math.sin(a.freq * s)
    if a.kind == "pulse":
        return a.amplitude if s < a.duration else 0.0
    if s >= a.times[-1] and not a.hold_last:
        return 0.0
    return a.values[max(i for i, ti in enumerate(a.times) if ti <= s)]


def _u(net: Network, attacks: Sequence[Attack], t: float, width: int) -> np.ndarray:
    """The joint input at time ``t``."""
    u = np.zeros(width)
    for a in attacks:
        u[_input_index(net, a)] += _wave(a, t)
    return u


def _reference(sim: Simulator, t: np.ndarray, attacks: Sequence[Attack],
               topologies: Sequence[tuple[float, frozenset[str]]] | None = None
               ) -> np.ndarray:
    """The joint state on the samples ``t``, by solve_ivp between breakpoints."""
    net = sim.network
    topologies = topologies or [(0.0, frozenset(net.ids))]
    bps = sorted({0.0, float(t[-1])} | {tt for tt, _ in topologies}
                 | {b for a in attacks for b in a.breakpoints() if b < t[-1]})
    n = net.dims["n"]
    z = np.zeros(n + sim.no)
    out = np.zeros((t.size, z.size))
    for lo, hi in zip(bps[:-1], bps[1:], strict=True):
        conn = [c for tt, c in topologies if tt <= lo + 1e-12][-1]
        topo = joint_matrices(net, conn, sim.gains, sim.kind)
        width = topo.G.shape[1]
        # the waveform on [lo, hi): at hi itself its left limit (a jump is not in it)
        sol = solve_ivp(lambda s, x, topo=topo, width=width, hi=hi: topo.F @ x
                        + topo.G @ _u(net, attacks, min(s, hi - 1e-13), width),
                        (lo, hi), z, method="DOP853", rtol=1e-12, atol=1e-14,
                        dense_output=True)
        sel = (t >= lo - 1e-12) & (t <= hi + 1e-12)
        out[sel] = sol.sol(t[sel]).T
        z = sol.y[:, -1]
    return out


def _held(sim: Simulator, t: np.ndarray, attacks: Sequence[Attack]) -> np.ndarray:
    """The former simulator: every input held at its step-start sample."""
    topo = sim._topology(frozenset(sim.network.ids))
    cols = tuple(range(topo.G.shape[1]))
    z = np.zeros(topo.F.shape[0])
    out = [z]
    for k in range(t.size - 1):
        Phi, Gam = discretise(topo, float(t[k + 1] - t[k]), cols)
        u = np.zeros(len(cols))           # the former samples: Attack.value at t_k
        for a in attacks:
            u[_input_index(sim.network, a)] += float(a.value(t[k:k + 1])[0])
        z = Phi @ z + Gam @ u
        out.append(z)
    return np.array(out)


def _rel(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.abs(a - b).max() / np.abs(b).max())


def _states(res, sim: Simulator) -> np.ndarray:
    parts = [res.x, res.x_hat] + ([res.chi] if sim.kind == "retrofit" else [])
    return np.hstack(parts)


CASES = {
    "ramp on r": [Attack("s2", "r", 0, "ramp", 0.8, start=1.0)],
    "ramp on x, off grid": [Attack("s1", "x", 1, "ramp", -1.3, start=0.73)],
    "sine on x": [Attack("s1", "x", 0, "sin", 1.0, start=0.5, freq=3.0)],
    "sine into y and w (feedthrough)": [Attack("s2", "y", 0, "sin", 0.7, start=1.05,
                                               freq=5.0),
                                        Attack("s1", "w", 0, "sin", 0.4, start=0.3,
                                               freq=2.0)],
    "one column: ramp, step, two sines": [
        Attack("s1", "x", 0, "ramp", 0.5, start=0.2),
        Attack("s1", "x", 0, "step", -0.3, start=1.5),
        Attack("s1", "x", 0, "sin", 0.6, start=0.4, freq=4.0),
        Attack("s1", "x", 0, "sin", -0.2, start=1.1, freq=4.0),     # same pair
        Attack("s1", "x", 0, "sin", 0.9, start=0.0, freq=1.5)],
}


@pytest.mark.parametrize("design", ["retrofit", "conventional"])
@pytest.mark.parametrize("case", list(CASES))
def test_ramps_and_sines_against_solve_ivp(case: str, design: str) -> None:
    net, attacks = _net(), CASES[case]
    sim = Simulator(net, GAINS, design=design, dt=DT)
    res = sim.run(3.0, attacks=attacks)
    want = _reference(sim, res.t, attacks)
    got = _states(res, sim)
    assert _rel(got, want) < 1e-8, case
    # the outputs at the samples (feedthrough of the sample value included)
    topo = sim._topology(frozenset(net.ids))
    u = np.array([_u(net, attacks, float(tk), topo.G.shape[1]) for tk in res.t])
    y_want = want @ topo.Cz["y"].T + u @ topo.Du["y"].T
    assert_allclose(res.y, y_want, rtol=0, atol=1e-8 * np.abs(y_want).max())
    # the held input of the former simulator is far off at this step: the test can fail
    assert _rel(_held(sim, res.t, attacks), want) > 1e-3, case


def test_scalar_closed_forms() -> None:
    """x' = -a x + u: the ramp and the sine responses in closed form, at dt = 0.1."""
    a, k, w = 2.0, 0.7, 5.0
    net = Network([Subsystem("s", [[-a]], [[0.0]], [[0.0]], [[1.5]], B=[[3.0]])])
    res = simulate(net, None, 4.0, design="zero", dt=DT,
                   attacks=[Attack("s", "x", 0, "ramp", k, start=1.0)])
    s = np.clip(res.t - 1.0, 0, None)
    x = k / a * s - k / a**2 * (1 - np.exp(-a * s))
    assert_allclose(res.x[:, 0], x, rtol=1e-10, atol=1e-13)
    res = simulate(net, None, 4.0, design="zero", dt=DT,
                   attacks=[Attack("s", "x", 0, "sin", k, start=1.0, freq=w)])
    s = np.clip(res.t - 1.0, 0, None)
    x = k * (a * np.sin(w * s) - w * np.cos(w * s) + w * np.exp(-a * s)) / (a**2 + w**2)
    x[res.t < 1.0] = 0.0
    assert_allclose(res.x[:, 0], x, rtol=1e-10, atol=1e-13)


def test_closed_loop_path_uses_the_exact_terms() -> None:
    """on_step steps one sample at a time: same numbers as the block path, and an
    alarm-triggered cut equals the same cut given as an event (against solve_ivp)."""
    net = _net()
    attacks = [Attack("s1", "x", 0, "ramp", 0.9, start=0.5),
               Attack("s2", "y", 0, "sin", 0.5, start=0.2, freq=4.0)]
    sim = Simulator(net, GAINS, design="retrofit", dt=DT)
    free = sim.run(3.0, attacks=attacks)
    loop = sim.run(3.0, attacks=attacks, on_step=lambda t, eps: ())
    assert_allclose(loop.x_hat, free.x_hat, rtol=0, atol=1e-13)
    assert_allclose(loop.residual, free.residual, rtol=0, atol=1e-13)
    cut = sim.run(3.0, attacks=attacks,
                  on_step=lambda t, eps: ("s2",) if t >= 1.45 else ())
    assert cut.alarms == {"s2": pytest.approx(1.5)}
    planned = sim.run(3.0, attacks=attacks, events=[disconnect(["s2"], 1.5)])
    assert_allclose(_states(cut, sim), _states(planned, sim), rtol=0, atol=1e-12)
    want = _reference(sim, cut.t, attacks, [(0.0, frozenset(net.ids)),
                                            (1.5, frozenset({"s1"}))])
    assert _rel(_states(cut, sim), want) < 1e-8


def test_steps_pulses_arrays_and_references_are_unchanged() -> None:
    """Piecewise-constant inputs take the former (held) path: the same numbers."""
    net = _net()
    attacks = [Attack("s1", "x", 0, "step", 0.5, start=0.35),
               Attack("s2", "w", 0, "pulse", -1.0, start=0.6, duration=0.77),
               Attack("s1", "y", 0, "array", 1.0, start=1.2, times=(0.0, 0.15, 0.5),
                      values=(0.3, -0.6, 0.2))]
    sim = Simulator(net, GAINS, design="retrofit", dt=DT)
    res = sim.run(3.0, attacks=attacks)
    assert_allclose(_states(res, sim), _held(sim, res.t, attacks), rtol=0, atol=1e-12)
    assert _rel(_states(res, sim), _reference(sim, res.t, attacks)) < 1e-8


def test_discretisation_blocks() -> None:
    """The augmented exponential's blocks against quadrature of their integrals."""
    net = _net()
    topo: JointMatrices = joint_matrices(net, frozenset(net.ids), GAINS, "eq2")
    cols = (0, 1, 2)
    h, w = 0.3, 7.0
    plan = InputPlan(ramps=(1,), sines=((2, w),))
    Phi, Gam = discretise_exact(topo, h, cols, plan)
    Phi0, Gam0 = discretise(topo, h, cols)
    assert_allclose(Phi, Phi0, rtol=0, atol=1e-14)
    assert_allclose(Gam[:, :3], Gam0, rtol=0, atol=1e-14)
    # Gauss-Legendre quadrature of int_0^h exp(F (h - s)) G_c f(s) ds
    from scipy.linalg import expm

    nodes, weights = np.polynomial.legendre.leggauss(40)
    s = (nodes + 1) * h / 2
    E = np.array([expm(topo.F * (h - si)) for si in s])

    def quad(col: int, f: np.ndarray) -> np.ndarray:
        return np.einsum("k,kij,j->i", weights * h / 2 * f, E, topo.G[:, col])

    assert_allclose(Gam[:, 3], quad(1, s), rtol=0, atol=1e-12)
    assert_allclose(Gam[:, 4] + Gam0[:, 2], quad(2, np.cos(w * s)), rtol=0, atol=1e-12)
    assert_allclose(Gam[:, 5], quad(2, np.sin(w * s)), rtol=0, atol=1e-12)


def test_plan_step_inputs_and_size() -> None:
    atts = [Attack("s1", "x", 0, "ramp", 2.0, start=0.2),
            Attack("s1", "x", 0, "sin", 1.5, start=0.1, freq=3.0),
            Attack("s1", "y", 0, "step", 1.0, start=0.0)]
    plan = input_plan(atts, [4, 4, 7])
    assert plan == InputPlan(ramps=(4,), sines=((4, 3.0),)) and plan.width == 3
    t = np.array([0.0, 0.1, 0.2, 0.3])
    extra = step_inputs(plan, atts, [4, 4, 7], t)
    assert_allclose(extra[:, 0], [0.0, 0.0, 2.0, 2.0])
    th = 3.0 * np.array([0.0, 0.0, 0.1, 0.2])
    assert_allclose(extra[:, 1], [0.0, *(1.5 * np.sin(th[1:]))])
    assert_allclose(extra[:, 2], [0.0, *(1.5 * np.cos(th[1:]))])
    # the memory bound counts the extra columns: one per ramp, two per sine
    net = _net()
    base = trajectory_size(net, 1.0, 0.1, attacks=atts[2:]).width
    assert trajectory_size(net, 1.0, 0.1, attacks=atts).width == base + 2 + 3
    assert math.isfinite(base)
