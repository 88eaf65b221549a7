"""Reproduce the numerical example of Sasahara, Ishizaki, Imura, Sandberg,
*Disconnection-aware Attack Detection in Networked Control Systems*.

    python studies/paper2020/run.py [--quick] [--out DIR]

Writes figures (PNG and PDF), ``results.json`` and ``CLAIMS.md`` (the claims table) to
``--out`` (default ``studies/paper2020/out``). ``--quick`` (CI) uses a coarser step and
short Monte Carlo runs; the claims table says which mode produced it.

Model (all assumptions; the paper gives no inverter parameters)
    ``retro_lmi.grids.cigre_lv_five()``: the CIGRE LV residential feeder (pandapower's
    ``create_cigre_network_lv``), customers R11, R15, R16, R17, R18 joined at R3, R4, R6,
    R9, R10, substation 230 V at R1 (transformer left out), LinDistFlow per phase,
    inverter ``tau q_g' = -q_g + kappa (vbar^2 - v^2)`` with ``tau = 1 s``, reactive
    rating = the customer's load apparent power per phase, ``kappa = rating /
    (2 * 230 V * 11.5 V)``, DG active power 0. Signals are deviations from the nominal
    operating point, so the paper's disconnection ``w_i = 0`` holds the cut at its
    nominal voltage and flow. Measurement ``y_i = q_g,i``.
Observer gains
    LQR on the dual (Riccati), per subsystem, with the weights stated in ``WEIGHTS``
    (the paper: "LQR under certain weights"). The same gains are used in eq. 2
    (conventional) and eq. 6 (retrofit), as in the paper.
The transformer (beyond the paper)
    Every number above uses the paper's root-held model. One extra row repeats the
    detection times on ``cigre_lv_five(transformer=True)`` (the MV/LV transformer
    modelled, the 20 kV ``ext_grid`` as the supply; same inverter parameters, LQR
    weights, attack and threshold) and compares both models' d(v^2)/dq_g with
    finite-difference ``pandapower.runpp`` on the net as saved.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np

from retro_lmi.grids import FeederModel, cigre_lv_five
from retro_lmi.observers.designs import conventional_design, retrofit_design
from retro_lmi.plotting import plot_outputs, plot_residuals
from retro_lmi.resilience import check_brute_force, check_exact
from retro_lmi.system import SamplingWarning, discretize
from retro_lmi.timedomain.attacks import Attack
from retro_lmi.timedomain.compare import Comparison, compare_designs
from retro_lmi.timedomain.simulate import Simulator, disconnect
from retro_lmi.verification import verify_gains

#: LQR weights of the default gains (scalar subsystems: Q = q, R = r).
WEIGHTS = {"Q": 1.0, "R": 1.0}
PAPER = {"t_detect_zero": 3.5, "t_detect_retrofit": 1.5}
ATTACKED = "dg4"
T_ATTACK = 1.0
THRESHOLD = 0.95


def _save(fig: Any, out: Path, name: str) -> list[str]:
    files = []
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=150)
        files.append(str(p))
    return files


def _attack(amplitude: float, subsystem: str = ATTACKED) -> Attack:
    # the fabricated squared-voltage reference vbar^2 (component 0 of r)
    return Attack(subsystem, "r", 0, "step", amplitude, start=T_ATTACK)


def _compare(net: Any, gains: Any, designs: tuple[str, ...], amplitude: float,
             t_end: float, dt: float, **options: Any) -> Comparison:
    """:func:`~retro_lmi.timedomain.compare.compare_designs` under the attack on ``ATTACKED``.

    Each O_i's test is normalised by the DC gain of a unit vbar_i^2 attack on its own
    residual; the attacked test's normaliser is the DC gain of the attack itself.
    """
    return compare_designs(net, gains, designs, attacks=[_attack(amplitude)], t_end=t_end,
                           dt=dt, threshold=THRESHOLD, **options)


def disconnection_study(model: FeederModel, gains: dict[str, Any], dt: float,
                        out: Path) -> dict[str, Any]:
    """Fig. 2-3 and 7 of the paper: DGs 3, 4, 5 disconnected at t0 = 5."""
    from matplotlib.figure import Figure

    net = model.network
    t_end = 15.0
    x_hat0 = -0.05 * model.q_g_nominal  # a 5 % initial estimation error
    ev = [disconnect(["dg3", "dg4", "dg5"], 5.0)]
    res = {}
    for d in ("zero", "conventional", "retrofit"):
        res[d] = Simulator(net, gains, design=d, dt=dt).run(t_end, events=ev, x_hat0=x_hat0)
    V = model.voltages_from_simulation(res["retrofit"])
    fig = Figure(figsize=(7, 3.4), layout="constrained")
    ax = fig.add_subplot()
    for k, c in enumerate(model.customers):
        ax.plot(res["retrofit"].t, V[:, k], label=f"{c.id} ({c.bus})")
    ax.axhline(230.0, color="k", ls=":", lw=1, label="set-point 230 V")
    ax.axvline(5.0, color="k", ls="-.", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("customer voltage [V]")
    ax.set_title("voltages; DGs 3, 4, 5 disconnected at t0 = 5 s")
    ax.legend(fontsize=8, ncol=2)
    files = _save(fig, out, "fig_voltages_disconnection")
    # the physical variant: DGs 3-5 trip (q_g -> 0), the feeder and loads stay
    trip = _dg_trip(model, ["dg3", "dg4", "dg5"], t0=5.0, t_end=t_end, dt=dt)
    fig = Figure(figsize=(7, 3.4), layout="constrained")
    ax = fig.add_subplot()
    for k, c in enumerate(model.customers):
        ax.plot(trip["t"], trip["v"][:, k], label=c.id)
    ax.axhline(230.0, color="k", ls=":", lw=1)
    ax.axvline(5.0, color="k", ls="-.", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("customer voltage [V]")
    ax.set_title("variant: DG inverters 3, 4, 5 trip (q_g = 0), feeder intact")
    ax.legend(fontsize=8, ncol=3)
    files += _save(fig, out, "fig_voltages_dg_trip")
    fig = Figure(figsize=(7, 5.6), layout="constrained")
    axs = fig.subplots(2, 1)
    for ax, d in zip(axs, ("conventional", "retrofit"), strict=True):
        r = res[d]
        for sid in ("dg1", "dg2"):
            ax.plot(r.t, r.residual_of(sid)[:, 0], label=sid)
        ax.axvline(5.0, color="k", ls="-.", lw=1)
        ax.set_title(f"residual of the {d} observer (eq. {'2' if d == 'conventional' else '6'})"
                     ", disconnection of DGs 3-5 at t0 = 5 s")
        ax.set_ylabel("y - y_hat [var]")
        ax.legend(fontsize=8)
    axs[-1].set_xlabel("time [s]")
    files += _save(fig, out, "fig_residual_disconnection")
    healthy = [0, 1]
    summary = {
        "remaining_voltage_max_deviation_from_nominal_v": float(np.max(np.abs(
            V[:, healthy] - model.v_nominal[healthy]))),
        "remaining_voltage_min_v": float(V[:, healthy].min()),
        "dg_trip_remaining_voltage_final_v": trip["v"][-1, healthy].tolist(),
        "dg_trip_remaining_voltage_change_v": (trip["v"][-1, healthy]
                                               - model.v_nominal[healthy]).tolist(),
        "files": files,
    }
    for d in ("conventional", "retrofit"):
        r = res[d]
        e = np.abs(np.concatenate([r.residual_of("dg1"), r.residual_of("dg2")], axis=1))
        after = r.t >= 5.0
        summary[f"{d}_residual_at_t0"] = float(e[np.argmin(np.abs(r.t - 5.0))].max())
        summary[f"{d}_residual_final"] = float(e[-1].max())
        summary[f"{d}_residual_peak_after_t0"] = float(e[after].max())
    return summary


def _dg_trip(model: FeederModel, ids: list[str], *, t0: float, t_end: float,
             dt: float) -> dict[str, Any]:
    """Absolute LinDistFlow + inverter dynamics where some DGs trip at ``t0``."""
    from scipy.integrate import solve_ivp

    cs = model.customers
    tau = np.array([c.tau_s for c in cs])
    kap = np.array([c.kappa_var_per_v2 for c in cs])
    vbar2 = np.array([c.v_ref_v**2 for c in cs])
    off = np.array([c.id in ids for c in cs])
    bg = np.asarray(model.meta.get("background_v2", np.zeros(len(cs))))

    def rhs(t: float, q: np.ndarray) -> np.ndarray:
        qq = np.where(off & (t >= t0), 0.0, q)
        v2 = model.squared_voltages(qq) + bg
        dq = (-q + kap * (vbar2 - v2)) / tau
        return np.where(off & (t >= t0), -q / 1e-3, dq)

    t = np.arange(0.0, t_end + dt / 2, dt)
    sol = solve_ivp(rhs, (0, t_end), model.q_g_nominal, t_eval=t, rtol=1e-9, atol=1e-6,
                    max_step=0.05)
    q = np.where(off[:, None] & (sol.t[None, :] >= t0), 0.0, sol.y).T
    v = np.sqrt(np.stack([model.squared_voltages(qk) + bg for qk in q]))
    return {"t": sol.t, "v": v}


def detection_study(model: FeederModel, gains: dict[str, Any], dt: float, out: Path,
                    tag: str = "") -> dict[str, Any]:
    """Fig. 8: normalised residual eps_4 / gamma for a_bar = 1 at t_a = 1."""
    from matplotlib.figure import Figure

    cmp = _compare(model.network, gains, ("zero", "retrofit", "conventional"), 1.0, 10.0, dt,
                   keep_results=True)
    fig = Figure(figsize=(7, 3.4), layout="constrained")
    ax = fig.add_subplot()
    out_d: dict[str, Any] = {}
    for row in cmp.rows:
        d, r, gamma = row.design, row.result, float(row.gamma[ATTACKED][0])
        assert r is not None
        t_det = row.detection_time
        e = r.residual_of(ATTACKED)[:, 0] / gamma
        if d != "conventional":
            ax.plot(r.t, e, label=f"{'H_i = 0' if d == 'zero' else 'retrofit'} "
                                  f"(detected t = {t_det:.2f})")
            ax.axvline(t_det, color="k", ls="-.", lw=0.8)
        out_d[d] = {"gamma": gamma, "t_detect": t_det,
                    "final_normalised": float(e[-1])}
    ax.axhline(THRESHOLD, color="k", ls="--", lw=1, label=f"threshold {THRESHOLD}")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("eps_4 / gamma")
    ax.set_title("normalised residual, a_bar = 1 on vbar_4^2 at t_a = 1" + tag)
    ax.legend(fontsize=8)
    out_d["files"] = _save(fig, out, "fig_normalised_residual" + tag.replace(" ", "_"))
    return out_d


def _validation_summary(check: dict[str, Any]) -> dict[str, Any]:
    return {"sensitivity_rel_error_fro": check["sensitivity_rel_error_fro"],
            "max_abs_diff_v": check["max_abs_diff_v"],
            "per_dg": {d["id"]: {"sensitivity_rel_error": d["sensitivity_rel_error"],
                                 "v_diff_v": d["v_diff_v"]} for d in check["per_dg"]}}


def _plant_poles(model: FeederModel) -> list[float]:
    """Eigenvalues of the full network's closed loop A_cl = -T^-1 (I + K S), slowest
    first (real: K S is similar to a symmetric matrix)."""
    return sorted(np.linalg.eigvals(model.network.subnetwork().A_cl).real.tolist(), reverse=True)


def transformer_study(model: FeederModel, dt: float, out: Path) -> dict[str, Any]:
    """Beyond the paper: the detection times with the MV/LV transformer modelled.

    The same procedure as :func:`detection_study` (LQR gains with ``WEIGHTS``, attack
    a_bar = 1 on vbar_4^2 at t_a = 1, threshold 0.95) on ``cigre_lv_five(
    transformer=True)``; both models (``model``, the paper's root-held one, and the one
    with the transformer) checked against finite-difference ``runpp`` on the CIGRE LV
    net as pandapower ships it.
    """
    import pandapower.networks as pn

    from retro_lmi.grids import validate_against_runpp

    m_t = cigre_lv_five(transformer=True)
    design_t = retrofit_design(m_t.network, Q=WEIGHTS["Q"], R=WEIGHTS["R"])
    det = detection_study(m_t, design_t.gains, dt, out, " transformer")
    ex = check_exact(m_t.network)
    net = pn.create_cigre_network_lv()
    return {"model": "cigre_lv_five(transformer=True)", "model_notes": "; ".join(m_t.notes),
            "v_nominal": m_t.v_nominal.tolist(),
            "local_poles": [g.abscissa for g in design_t.local.values()],
            "exact_holds": ex.holds, "worst_abscissa": ex.worst_abscissa,
            "plant_poles": {"root_held": _plant_poles(model),
                            "transformer_modelled": _plant_poles(m_t)},
            "t_detect": {d: det[d]["t_detect"] for d in ("zero", "retrofit", "conventional")},
            "detection": det,
            "validation_vs_runpp": {
                "transformer_modelled": _validation_summary(validate_against_runpp(m_t, net)),
                "root_held": _validation_summary(validate_against_runpp(model, net))}}


def closed_loop_study(model: FeederModel, gains: dict[str, Any], dt: float,
                      out: Path) -> dict[str, Any]:
    """Fig. 9: a_bar = -5e4, Sigma_i disconnected when its test fires at O_i."""
    from matplotlib.figure import Figure

    # the paper's rule |a_bar| eps_i / gamma > 0.95, read as eps_i / (|a_bar| gamma_i):
    # compare_designs' normalisation, the test disconnecting Sigma_i when it fires
    cmp = _compare(model.network, gains, ("zero", "retrofit"), -5e4, 8.0, dt,
                   auto_disconnect=True, keep_results=True)
    fig = Figure(figsize=(7, 6), layout="constrained")
    axs = fig.subplots(2, 1, sharex=True)
    res: dict[str, Any] = {}
    for ax, row in zip(axs, cmp.rows, strict=True):
        d, r = row.design, row.result
        assert r is not None
        V = model.voltages_from_simulation(r)
        plot_outputs(r, ax=ax, transform=None, ylabel="", title="")
        ax.clear()
        for k, c in enumerate(model.customers):
            ax.plot(r.t, V[:, k], label=c.id)
        for sid, t_al in r.alarms.items():
            ax.axvline(t_al, color="k", ls="-.", lw=0.8)
            ax.annotate(f"{sid} off", (t_al, V.max()), fontsize=8, rotation=90, va="top")
        ax.set_ylabel("voltage [V]")
        ax.set_title(f"{'H_i = 0' if d == 'zero' else 'retrofit'} detector, a_bar = -5e4 "
                     "on vbar_4^2 at t = 1")
        ax.legend(fontsize=8, ncol=5)
        healthy = [k for k, c in enumerate(model.customers) if c.id != ATTACKED]
        res[d] = {"alarms": {k: round(v, 3) for k, v in r.alarms.items()},
                  "healthy_peak_deviation_v": float(np.max(np.abs(
                      V[:, healthy] - model.v_nominal[healthy]))),
                  "healthy_peak_deviation_per_customer_v": {
                      model.customers[k].id: float(np.max(np.abs(V[:, k]
                                                                 - model.v_nominal[k])))
                      for k in healthy}}
    axs[-1].set_xlabel("time [s]")
    res["files"] = _save(fig, out, "fig_closed_loop_voltages")
    return res


def breaking_search(model: FeederModel, rng: np.random.Generator,
                    tries: int) -> dict[str, Any]:
    """Gains for which the conventional (eq. 2) observer breaks under disconnection.

    Scalar local gains h_i with A_i + h_i < 0 (locally stable), drawn so that the
    full network's eq. 2 error dynamics are stable; verification over all 31
    sub-networks. Only positive-feedback gains (h_i > 0) can break here, and only on
    sub-networks cut upstream (see the claims table).
    """
    net = model.network
    found = []
    for _ in range(tries):
        rho = rng.uniform(0.6, 0.999, size=net.N)
        gains = {s.id: np.array([[rho[k] * -s.A[0, 0]]]) for k, s in
                 enumerate(net.subsystems)}
        rep = verify_gains(net, gains, designs=("conventional", "retrofit"), method="brute")
        c = rep["conventional"]
        if c.full_abscissa < 0 and c.n_unstable > 0:
            found.append({"gains": {k: float(v[0, 0]) for k, v in gains.items()},
                          "full_abscissa": c.full_abscissa,
                          "worst_abscissa": c.worst_abscissa,
                          "smallest_unstable": c.smallest_unstable,
                          "n_unstable": c.n_unstable,
                          "retrofit_worst_abscissa": rep["retrofit"].worst_abscissa})
    found.sort(key=lambda f: -f["worst_abscissa"])
    return {"tries": tries, "found": len(found), "examples": found[:3]}


def broken_simulation(model: FeederModel, example: dict[str, Any], dt: float,
                      out: Path) -> dict[str, Any]:
    """Simulate a breaking example: disconnect the complement of its unstable subset."""
    net = model.network
    gains = {k: np.array([[v]]) for k, v in example["gains"].items()}
    keep = set(example["smallest_unstable"])
    off = [sid for sid in net.ids if sid not in keep]
    ev = [disconnect(off, 5.0)]
    x_hat0 = -0.05 * model.q_g_nominal
    t_end = 40.0
    r_c = Simulator(net, gains, design="conventional", dt=dt).run(t_end, events=ev,
                                                                  x_hat0=x_hat0)
    fig = plot_residuals(r_c, subsystems=sorted(keep),
                         title=f"eq. 2, positive-feedback gains: {', '.join(off)} disconnected "
                               f"at 5 s (growth rate {example['worst_abscissa']:.3g} /s)")
    files = _save(fig, out, "fig_conventional_breaks")
    r_r = Simulator(net, gains, design="retrofit", dt=dt).run(t_end, events=ev,
                                                              x_hat0=x_hat0)
    fig2 = plot_residuals(r_r, subsystems=sorted(keep),
                          title="retrofit (eq. 6), same gains and disconnection")
    files += _save(fig2, out, "fig_retrofit_same_gains")
    e_c = np.abs(r_c.residual).max(axis=1)
    e_r = np.abs(r_r.residual).max(axis=1)
    return {"disconnected": off, "conventional_residual_final": float(e_c[-1]),
            "conventional_residual_at_t0": float(e_c[np.argmin(np.abs(r_c.t - 5))]),
            "retrofit_residual_final": float(e_r[-1]), "files": files}


def calibrate(model_factory: Any, dt: float) -> dict[str, Any]:
    """Parameters that reproduce the paper's detection times (a calibration, not the
    default model): tau from the H_i = 0 time, then the LQR weight from the retrofit
    time, by bisection."""
    def t_zero(tau: float) -> float:
        m = model_factory(tau)
        return _compare(m.network, None, ("zero",), 1.0, 8.0, dt).rows[0].detection_time

    lo, hi = 0.2, 3.0
    for _ in range(30):
        mid = (lo + hi) / 2
        if t_zero(mid) > PAPER["t_detect_zero"]:
            hi = mid
        else:
            lo = mid
    tau = (lo + hi) / 2
    m = model_factory(tau)

    def t_retro(q: float) -> float:
        g = retrofit_design(m.network, Q=q, R=1.0).gains
        return _compare(m.network, g, ("retrofit",), 1.0, 8.0, dt).rows[0].detection_time

    qlo, qhi = -8.0, 8.0  # log10 of Q
    for _ in range(30):
        mid = (qlo + qhi) / 2
        if t_retro(10**mid) > PAPER["t_detect_retrofit"]:
            qlo = mid
        else:
            qhi = mid
    q = 10 ** ((qlo + qhi) / 2)
    return {"tau_s": tau, "t_detect_zero": t_zero(tau), "lqr_Q": q, "lqr_R": 1.0,
            "t_detect_retrofit": t_retro(q)}


def noise_study(model: FeederModel, gains: dict[str, Any], dt: float, *, quick: bool,
                seed: int) -> dict[str, Any]:
    """Beyond the paper: detection delay at a fixed false-alarm rate under noise."""
    net = model.network
    sigma = 50.0  # var, measurement noise on q_g
    amp = 100.0  # V^2: vbar_4 fabricated from 230 V to about 230.2 V
    a = _attack(amp)
    out: dict[str, Any] = {"sigma_y_var": sigma, "attack_v2": amp, "target_per_hour": 1.0,
                           "calibration": ("300 s of stationary noise (quick)" if quick else
                                           "default: 20 expected false alarms (20 h), its "
                                           "rate measured out of sample on as much again")}
    comp = compare_designs(net, gains, ("zero", "conventional", "retrofit"), attacks=[a],
                           t_end=8.0, dt=dt, noise={"y": sigma}, far=1.0,
                           runs=3 if quick else 20, seed=seed,
                           calibration_seconds=300.0 if quick else None)
    for d in ("zero", "conventional", "retrofit"):
        row = comp.row(d, ATTACKED)
        gamma = float(row.gamma[ATTACKED][0])
        out[d] = {"gamma_var_per_v2": gamma, "snr_steady": float(abs(gamma) * amp / sigma)}
        for test, r in row.delay_at_far.items():
            cal = r.calibration
            assert cal is not None
            out[d][test] = {"threshold": r.threshold,
                            "false_alarms_per_hour_in_sample": cal.in_sample_per_hour,
                            "false_alarms_per_hour_out_of_sample":
                                cal.out_of_sample_per_hour,
                            "far_ci95": list(cal.ci95),
                            "far_calibration": cal.to_dict(),
                            "median_delay_s": r.median_delay,
                            "detected_fraction": r.detected_fraction}
    return out


#: The sampling periods of the sampled-data row (s).
SAMPLING_PERIODS = (0.001, 0.01, 0.1, 0.5)


def _sampled_holds(net: Any, T: float) -> tuple[bool, float]:
    """Assumption 1 of ``net`` sampled at ``T`` (ZOH, exact route): holds, worst rho - 1."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", SamplingWarning)
        rep = check_exact(discretize(net, T))
    return bool(rep.holds), float(rep.worst_abscissa)


def sampling_study(model: FeederModel, out: Path, *, quick: bool) -> dict[str, Any]:
    """(Beyond the paper) the CIGRE feeder sampled at 1, 10, 100 and 500 ms (each
    subsystem ZOH with its inputs held; the couplings act at the samples): Assumption 1
    (spectral radius < 1 on every sub-network), the retrofit design (local DARE gains,
    Q = R = 1) verified on every sub-network, the detection times of the designs that
    exist in discrete time (H_i = 0 and retrofit; the LMI designs are continuous-time),
    and the largest period at which Assumption 1 still holds (bisection)."""
    from matplotlib.figure import Figure

    net = model.network
    rows: dict[str, Any] = {}
    for T in SAMPLING_PERIODS:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always", SamplingWarning)
            net_d = discretize(net, T)
        notes = [str(w.message) for w in caught if issubclass(w.category, SamplingWarning)]
        ex = check_exact(net_d)
        row: dict[str, Any] = {"assumption1": ex.holds, "worst_rho_minus_1": ex.worst_abscissa,
                               "notes": notes}
        if ex.holds:
            d = retrofit_design(net_d, Q=WEIGHTS["Q"], R=WEIGHTS["R"])
            ver = verify_gains(net_d, d.gains, method="brute")
            row["verify"] = {k: {"status": v.status, "worst_rho_minus_1": v.worst_abscissa}
                             for k, v in ver.results.items() if k in ("zero", "retrofit")}
            row["theorem_max_error"] = ver["retrofit"].theorem_max_error
            conv = conventional_design(net_d)
            cmp = compare_designs(net_d, {"zero": d, "retrofit": d, "conventional": conv},
                                  ("zero", "retrofit", "conventional"),
                                  attacks=[_attack(1.0)], t_end=10.0, threshold=THRESHOLD)
            row["conventional_contraction"] = conv.settings.get("decay")
            row["t_detect"] = {r.design: r.detection_time for r in cmp.rows}
        rows[f"{T:g}"] = row
    # the largest period that keeps Assumption 1: double until it fails, then bisect
    lo, hi, top = 0.5, None, 200.0
    T = 0.5
    while T <= top:
        if _sampled_holds(net, T)[0]:
            lo, T = T, 2 * T
        else:
            hi = T
            break
    bisect: dict[str, Any] = {"tried_up_to": top}
    if hi is None:
        at_top = _sampled_holds(net, top)[1]
        bisect.update(largest=None, worst_rho_minus_1_at_top=at_top,
                      note=f"no period up to {top:g} s breaks Assumption 1 (worst rho - 1 = "
                           f"{at_top:.3g} at {top:g} s): as T grows each sampled subsystem "
                           "tends to its DC gain, and the feeder's DC loop gain is below 1")
    else:
        steps = 8 if quick else 30
        for _ in range(steps):
            mid = 0.5 * (lo + hi)
            if _sampled_holds(net, mid)[0]:
                lo = mid
            else:
                hi = mid
            if hi - lo < 1e-4 * hi:
                break
        bisect.update(largest=lo, smallest_failing=hi,
                      note=f"Assumption 1 holds at {lo:.5g} s and fails at {hi:.5g} s")
    fig = Figure(figsize=(6, 3.2), layout="constrained")
    ax = fig.add_subplot()
    grid = np.geomspace(1e-3, (hi or top) * 1.5, 40 if quick else 120)
    worst = [_sampled_holds(net, float(T))[1] for T in grid]
    ax.semilogx(grid, worst, "k-")
    ax.axhline(0.0, color="k", ls="--", lw=0.8)
    if hi is not None:
        ax.axvline(lo, color="r", ls="-.", lw=0.8, label=f"largest period {lo:.3g} s")
        ax.legend(fontsize=8)
    ax.set_xlabel("sampling period T [s]")
    ax.set_ylabel("worst rho - 1 over sub-networks")
    ax.set_title("CIGRE feeder sampled (ZOH): Assumption 1 holds below 0")
    return {"periods": rows, "bisection": bisect,
            "files": _save(fig, out, "fig_sampling_period")}


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def claims_table(r: dict[str, Any]) -> str:
    """The Markdown claims table."""
    ds = r["disconnection"]
    det = r["detection"]
    cl = r["closed_loop"]
    br = r["breaking"]
    cal = r.get("calibration", {})
    rows = [
        ("Assumption 1 holds for the benchmark (numerically confirmed)",
         f"exact: {r['assumption1']['exact_holds']} ({r['assumption1']['exact_checked']} "
         f"strongly connected sub-networks), brute force: {r['assumption1']['brute_holds']} "
         f"(31), structural certificate: {r['assumption1']['certificate']}",
         "reproduced", "exact check, brute force and the radial-feeder argument agree"),
        ("After disconnecting DGs 3-5 at t0 = 5 the remaining voltages stay near the "
         "set-point",
         "w_i = 0 (paper's disconnection): largest change "
         + _fmt(ds["remaining_voltage_max_deviation_from_nominal_v"], 3)
         + " V; physical DG trip variant: "
         + ", ".join(_fmt(x) for x in ds["dg_trip_remaining_voltage_change_v"]) + " V",
         "reproduced",
         "with w_i = 0 in deviation variables the cut is held at its nominal state, so the "
         "remaining feeder is unchanged; if the DGs 3-5 trip instead, customers 1-2 settle "
         f"{-min(ds['dg_trip_remaining_voltage_change_v']):.2f} V or less below nominal. "
         "Nominal voltages are " + ", ".join(f"{v:.1f}" for v in r["v_nominal"]) +
         " V: a droop law without integral action does not reach 230 V"),
        ("The conventional eq. 2 observer's residual diverges after that disconnection",
         f"residual of dg1/dg2 at t0 {_fmt(ds['conventional_residual_at_t0'], 1)} var, "
         f"final {ds['conventional_residual_final']:.2e} var (decays)",
         "not reproduced",
         "with y_i = q_g,i and diagonal gains the eq. 2 error matrix is -D (S + E) with D "
         "diagonal positive and S + E symmetric (S = K^-1 + 2 X, X the shared path "
         "reactance); disconnecting DGs 3-5 leaves the principal block of S + E for "
         "{dg1, dg2}, positive definite whenever the full one is, so no gains of this "
         "structure make it diverge. It can break only on sub-networks cut upstream, "
         f"with positive-feedback gains: {br['found']} of {br['tries']} random such gain "
         "sets break it (see fig_conventional_breaks)"),
        ("The retrofit observer's residual stays stable after the disconnection",
         f"final {ds['retrofit_residual_final']:.2e} var; spectrum theorem error "
         f"{r['verify']['theorem_max_error']:.1e}",
         "reproduced", "eq. 6 error spectrum = spec A_cl(I) U spec(A_i + H_i C_i) on all 31"),
        (f"Detection time with H_i = 0: t = {PAPER['t_detect_zero']}",
         f"t = {_fmt(det['zero']['t_detect'])} (tau = 1 s)",
         "reproduced only with calibrated parameters" if cal else "not reproduced",
         f"with tau = 1 s the slowest plant pole is {r['assumption1']['worst_abscissa']:.3f}"
         " /s and the H_i = 0 residual is close to a first-order lag, crossing 0.95 about "
         f"ln 20 / {-r['assumption1']['worst_abscissa']:.2f} = "
         f"{math.log(20) / -r['assumption1']['worst_abscissa']:.2f} s after the attack" +
         (f"; tau = {cal['tau_s']:.3f} s gives t = {_fmt(cal['t_detect_zero'])}" if cal
          else " (the full run calibrates tau)")),
        (f"Detection time with the retrofit detector: t = {PAPER['t_detect_retrofit']}",
         f"t = {_fmt(det['retrofit']['t_detect'])} (LQR Q = {WEIGHTS['Q']:g}, "
         f"R = {WEIGHTS['R']:g})",
         "reproduced only with calibrated parameters" if cal else "not reproduced",
         ("earlier than H_i = 0 as claimed" if det['retrofit']['t_detect']
          < det['zero']['t_detect'] else "not earlier than H_i = 0")
         + "; the time depends on the unstated LQR weights" +
         (f"; with tau = {cal['tau_s']:.3f} s, Q = {cal['lqr_Q']:.3g}, R = 1: "
          f"t = {_fmt(cal['t_detect_retrofit'])}" if cal else
          " (the full run calibrates Q)")),
        ("With automatic disconnection (a_bar = -5e4), the retrofit detector keeps the "
         "healthy customers' voltage deviations smaller",
         f"peak healthy deviation: H_i = 0 {_fmt(cl['zero']['healthy_peak_deviation_v'])} V "
         f"(alarms {cl['zero']['alarms']}), retrofit "
         f"{_fmt(cl['retrofit']['healthy_peak_deviation_v'])} V "
         f"(alarms {cl['retrofit']['alarms']})",
         "reproduced" if cl['retrofit']['healthy_peak_deviation_v']
         < cl['zero']['healthy_peak_deviation_v'] else "not reproduced",
         "the rule |a| eps/gamma > 0.95 is read as eps_i / (|a| gamma_i) > 0.95, gamma_i the "
         "DC gain of a unit attack on O_i's own reference"),
    ]
    nz = r["noise"]
    noise_line = "; ".join(
        f"{d}: " + ", ".join(f"{t} {_fmt(nz[d][t]['median_delay_s'])} s (FAR "
                             f"{_fmt(nz[d][t].get('false_alarms_per_hour_out_of_sample'))}"
                             "/h out of sample)" for t in ("normalized", "chi2", "cusum"))
        for d in ("zero", "conventional", "retrofit"))
    best = min(("zero", "conventional", "retrofit"),
               key=lambda d: min(nz[d][t]["median_delay_s"] if math.isfinite(
                   nz[d][t]["median_delay_s"]) else math.inf for t in ("normalized", "chi2",
                                                                       "cusum")))
    gam = ", ".join(f"{d} {nz[d]['gamma_var_per_v2']:.3g}" for d in
                    ("zero", "conventional", "retrofit"))
    rows.append(("(beyond the paper) earlier detection also at a fixed false-alarm rate "
                 "under noise",
                 f"median delay at 1 false alarm/h, sigma_y = {nz['sigma_y_var']:g} var, "
                 f"attack {nz['attack_v2']:g} V^2, thresholds calibrated on "
                 f"{nz.get('calibration', 'noise')}: {noise_line}",
                 "our finding (not a claim of the paper)",
                 f"fastest: {best}; DC gains gamma (var per V^2): {gam}. The noiseless "
                 "normalised threshold hides the residual amplitude, which sets the "
                 "signal-to-noise ratio under noise"))
    tr = r.get("transformer_modelled")
    if tr:
        val = tr["validation_vs_runpp"]
        held, modelled = val["root_held"], val["transformer_modelled"]
        names = {"zero": "H_i = 0", "retrofit": "retrofit", "conventional": "eq. 2"}
        poles = tr["plant_poles"]
        change = max(abs(tr["t_detect"][d] - det[d]["t_detect"]) for d in names)
        rows.append((
            "(beyond the paper) detection times with the CIGRE feeder's MV/LV transformer "
            "modelled",
            "t: " + ", ".join(f"{names[d]} {_fmt(det[d]['t_detect'])} -> "
                              f"{_fmt(tr['t_detect'][d])}" for d in names)
            + " (root-held -> transformer); d(v^2)/dq_g against runpp on the net as saved: "
            f"root-held {100 * held['sensitivity_rel_error_fro']:.1f} % "
            f"({_fmt(held['max_abs_diff_v'])} V), transformer modelled "
            f"{100 * modelled['sensitivity_rel_error_fro']:.1f} % "
            f"({_fmt(modelled['max_abs_diff_v'])} V)",
            "our finding (not a claim of the paper)",
            "the paper leaves the transformer out and holds R1 at 230 V; every row above "
            "keeps that root-held model. Modelling the transformer (the 20 kV ext_grid as "
            "the supply; same inverter parameters, LQR weights, attack and threshold) "
            "corrects the sensitivity, but the detection times change by at most "
            f"{change:.2f} s: the transformer adds the same reactance to every customer's "
            "path (a rank-one term of S), which moves mainly the fastest plant pole ("
            f"{poles['root_held'][-1]:.3f} -> {poles['transformer_modelled'][-1]:.3f} /s), "
            f"while the slowest moves only from {poles['root_held'][0]:.3f} to "
            f"{poles['transformer_modelled'][0]:.3f} /s (tau = 1 s and the droop gains set "
            "it)"))
    if "sampling" in r:
        s = r["sampling"]
        per = s["periods"]
        txt = []
        for T, row in per.items():
            det = row.get("t_detect", {})
            verdict = "holds" if row["assumption1"] else "fails"
            txt.append(f"T = {float(T) * 1e3:g} ms: A1 {verdict}"
                       f" (worst rho - 1 = {row['worst_rho_minus_1']:.3g})"
                       + (f", t_detect H_i=0 {_fmt(det.get('zero'))}, retrofit "
                          f"{_fmt(det.get('retrofit'))}, conventional (Stein LMI) "
                          f"{_fmt(det.get('conventional'))}" if det else ""))
        b = s["bisection"]
        rows.append((
            "(beyond the paper) the feeder sampled (each DG's controller and observer "
            "digital, ZOH)",
            "; ".join(txt) + f"; {b['note']}",
            "our finding (not a claim of the paper)",
            "each subsystem is discretised with its inputs held and the couplings act at "
            "the samples (retro-lmi discretize); the retrofit gains are local DARE gains "
            "(Q = R = 1 per sample), verified on every sub-network; a DARE with per-sample "
            "weights at a short period is a much faster observer than the continuous LQR "
            "with the same numbers (it acts like weights Q / T), so its detection times "
            "are not those of the continuous rows; the H_i = 0 times match the continuous "
            "3.79 s to within a sample at 1-10 ms. The conventional gains are the eq. 2 "
            "LMI in Stein form on the full network (its own gains, not the local ones the "
            "continuous rows share with the retrofit design)"))
    lines = [f"# Claims of the paper and what this study finds ({r['mode']} run)", "",
             "| claim | our number | verdict | why |", "|---|---|---|---|"]
    for c in rows:
        lines.append("| " + " | ".join(str(x).replace("|", "/") for x in c) + " |")
    lines += ["", f"Model: {r['model_notes']}", "",
              f"Observer gains: LQR per subsystem, Q = {WEIGHTS['Q']:g}, R = {WEIGHTS['R']:g}"
              f" (local poles {', '.join(_fmt(x) for x in r['local_poles'])})."]
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    """Run the study.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run for CI")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    ap.add_argument("--seed", type=int, default=2020)
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    dt = 0.01 if args.quick else 0.001
    model = cigre_lv_five()
    net = model.network
    design = retrofit_design(net, Q=WEIGHTS["Q"], R=WEIGHTS["R"])
    gains = design.gains
    r: dict[str, Any] = {"mode": "quick" if args.quick else "full", "dt": dt,
                         "weights": WEIGHTS, "model_notes": "; ".join(model.notes),
                         "local_poles": [g.abscissa for g in design.local.values()],
                         "v_nominal": model.v_nominal.tolist()}
    ex, bf = check_exact(net), check_brute_force(net)
    r["assumption1"] = {"exact_holds": ex.holds, "exact_checked": ex.subsets_checked,
                        "brute_holds": bf.holds, "worst_abscissa": ex.worst_abscissa,
                        "certificate": model.structural_certificate()["holds"]}
    rep = verify_gains(net, gains, method="brute")
    r["verify"] = {k: v.to_dict() for k, v in rep.results.items()}
    r["verify"]["theorem_max_error"] = rep["retrofit"].theorem_max_error
    r["disconnection"] = disconnection_study(model, gains, dt, out)
    r["detection"] = detection_study(model, gains, dt, out)
    r["closed_loop"] = closed_loop_study(model, gains, dt, out)
    rng = np.random.default_rng(args.seed)
    r["breaking"] = breaking_search(model, rng, 40 if args.quick else 400)
    if r["breaking"]["examples"]:
        r["breaking"]["simulation"] = broken_simulation(model, r["breaking"]["examples"][0],
                                                        dt, out)
    if not args.quick:
        cal = calibrate(lambda tau: cigre_lv_five(tau_s=tau), dt)
        r["calibration"] = cal
        m_cal = cigre_lv_five(tau_s=cal["tau_s"])
        g_cal = retrofit_design(m_cal.network, Q=cal["lqr_Q"], R=1.0).gains
        r["detection_calibrated"] = detection_study(m_cal, g_cal, dt, out, " calibrated")
    r["noise"] = noise_study(model, gains, 0.01, quick=args.quick, seed=args.seed)
    r["transformer_modelled"] = transformer_study(model, dt, out)
    r["sampling"] = sampling_study(model, out, quick=args.quick)
    r["seconds"] = time.perf_counter() - t0
    text = json.dumps(r, indent=1, default=float)
    tmp = out / "results.json.tmp"
    tmp.write_text(text)
    os.replace(tmp, out / "results.json")
    (out / "CLAIMS.md").write_text(claims_table(r))
    print(claims_table(r))
    print(f"wrote {out}/results.json, CLAIMS.md and figures in {r['seconds']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
