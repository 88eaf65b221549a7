"""Study of Sasahara, Ishizaki, Imura, Sandberg, *Disconnection-aware attack detection
and isolation with separation-based detector reconfiguration*, IEEE Trans. Control
Systems Technology 30(4), 2022 (arXiv 2009.11205).

    python studies/detection2022/run.py [--quick] [--out DIR] [--runs K]
                                        [--calibration-seconds S]

Writes figures (PNG and PDF), ``results.json`` and ``CLAIMS.md`` (the claims table) to
``--out`` (default ``studies/detection2022/out``). ``--quick`` (CI) uses a coarser step
(0.05 s for the noise runs, 0.01 s for isolation), 120 s of calibration and 3 Monte
Carlo runs; the full mode 0.01 s / 0.001 s, the default calibration (20 expected false
alarms, so 20 h of stationary noise, and as much again for the out-of-sample rate) and
20 runs. ``--runs`` and
``--calibration-seconds`` reduce (or raise) either; the claims table says which mode
produced it.

What follows the paper
    Only the paper's abstract was available to us. Its claims, as the study states and
    tests them: (C1) the detection unit preserves its detection and isolation capability
    under any possible disconnection and separation (a retrofit-based design); (C2) the
    conventional distributed observer can lose stability after a disconnection; (C3)
    the separated subunit of the disconnected subsystem keeps monitoring it; (C4) the
    method applies to low-voltage distribution networks with distributed generators,
    shown on a benchmark network.
Everything else is our natural version (not the paper's)
    The models, parameters, attacks, noise levels, tests, false-alarm rate and figures
    below; the paper's own benchmark, parameters and numbers are unknown to us.

Models (assumptions)
    ``cigre_lv_five()`` (the CIGRE LV feeder of the 2020 paper, R1 held at 230 V),
    ``cigre_lv_five(transformer=True)`` (its MV/LV transformer modelled) and pandapower's
    ``case33bw()`` (Baran-Wu 33-bus, 12.66 kV; an MV feeder, not LV) with 10 DG
    inverters at the load buses ``CASE33_DG_BUSES``: three on the main feeder's first
    half, three on its second half, one on each of the first two laterals and two on
    the third (the longest), picked by position, not by any result. Same inverter law as
    the CIGRE model (``tau = 1 s``, rating = load apparent power per phase, 5 % droop),
    LinDistFlow, supply bus 0 as the root. Assumption 1 is checked on each and recorded,
    whatever it says.
Designs
    ``zero`` (eq. 2 with H_i = 0), ``conventional`` (eq. 2) and ``retrofit`` (eq. 6)
    with per-subsystem LQR gains ``WEIGHTS`` (as the 2020 study), and
    ``retrofit_kalman``: eq. 6 with the local Kalman-Bucy gains of the noise below.
Noise (assumptions, per DG i, white, held over each step)
    Sensor noise on y_i = q_g,i of intensity ``S_y = (SENSOR_FRACTION rating_i)^2 DT_REF``
    (1 % of the rating as a per-sample standard deviation at 100 Hz) and process noise
    on q_g,i' of intensity ``S_x = (PROCESS_FRACTION rating_i / tau_i)^2 DT_REF`` (a
    0.1 % voltage fluctuation at 100 Hz through the 5 % droop). A run with step ``dt``
    uses the per-sample standard deviations ``sqrt(S / dt)`` (the same intensities in
    both modes); the Kalman-Bucy gains use ``W_i = S_x``, ``V_i = S_y``.
Attacks
    Isolation: a unit step at 1 s on each subsystem's reference vbar_i^2 in turn
    (noise-free, the normalised test at 0.95). Detection under noise: a step of
    ``ATTACK_FRACTION v_ref^2`` (about a 0.1 % fabricated voltage reference) at 1 s on
    ``ATTACKED[model]``, each test's threshold calibrated for ``FAR`` false alarms/h.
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

sys.path.insert(0, str(Path(__file__).resolve().parent))

from after_cut import _save, roc_figure, separation_section  # noqa: E402  (third module)
from claims import claims_table, fastest  # noqa: E402  (the study's second module)

from retro_lmi.grids import FeederModel, cigre_lv_five, feeder_from_pandapower  # noqa: E402
from retro_lmi.observers.designs import retrofit_design  # noqa: E402
from retro_lmi.resilience import check_brute_force, check_exact  # noqa: E402
from retro_lmi.timedomain.attacks import Attack  # noqa: E402
from retro_lmi.timedomain.compare import FAR_TESTS, compare_designs  # noqa: E402
from retro_lmi.timedomain.detect import default_calibration_seconds  # noqa: E402
from retro_lmi.timedomain.isolation import isolate  # noqa: E402
from retro_lmi.verification import verify_gains  # noqa: E402

#: LQR weights of the default gains (scalar subsystems: Q = q, R = r), as paper2020.
WEIGHTS = {"Q": 1.0, "R": 1.0}
#: case33bw load buses with a DG (documented in the module docstring).
CASE33_DG_BUSES = (3, 6, 9, 12, 15, 17, 20, 23, 28, 32)
MODELS = ("cigre_root_held", "cigre_transformer", "case33bw_10dg")
MODEL_TITLES = {"cigre_root_held": "CIGRE LV, R1 held",
                "cigre_transformer": "CIGRE LV, transformer",
                "case33bw_10dg": "case33bw, 10 DGs"}
#: attacked subsystem of the noise study (CIGRE: as paper2020; case33bw: the DG at the
#: end of the main feeder, bus 17)
ATTACKED = {"cigre_root_held": "dg4", "cigre_transformer": "dg4", "case33bw_10dg": "dg6"}
DESIGNS = ("zero", "conventional", "retrofit", "retrofit_kalman")
T_ATTACK = 1.0
THRESHOLD = 0.95
FAR = 1.0  # false alarms per hour
DT_REF = 0.01  # s: the step at which the per-sample noise fractions are stated
SENSOR_FRACTION = 0.01
PROCESS_FRACTION = 0.02
ATTACK_FRACTION = 0.002


def build_models() -> dict[str, FeederModel]:
    """The three feeders of the study (see the module docstring)."""
    import pandapower.networks as pn

    case33 = feeder_from_pandapower(
        pn.case33bw(), list(CASE33_DG_BUSES), ids=[f"dg{k + 1}" for k in range(10)],
        tau_s=1.0, model="lindistflow", name="case33bw, 10 DGs")
    return {"cigre_root_held": cigre_lv_five(),
            "cigre_transformer": cigre_lv_five(transformer=True),
            "case33bw_10dg": case33}


def noise_levels(model: FeederModel, dt: float) -> dict[str, Any]:
    """Per-DG noise intensities, the per-sample sigmas at ``dt`` and the Kalman
    covariances (``retro-lmi/noise@1`` semantics) of the same noise."""
    s_y = {c.id: (SENSOR_FRACTION * c.rating_var) ** 2 * DT_REF for c in model.customers}
    s_x = {c.id: (PROCESS_FRACTION * c.rating_var / c.tau_s) ** 2 * DT_REF
           for c in model.customers}
    return {"intensity_y_var2_s": s_y, "intensity_x_var2_per_s": s_x,
            "noise": {"y": {k: math.sqrt(v / dt) for k, v in s_y.items()},
                      "x": {k: math.sqrt(v / dt) for k, v in s_x.items()}},
            "noise_cov": {k: {"process": s_x[k], "sensor": s_y[k]} for k in s_y}}


def design_gains(model: FeederModel, noise_cov: dict[str, Any]) -> dict[str, Any]:
    """``{design: {id: H_i} or None}`` and the local poles of the two gain sets."""
    net = model.network
    lqr = retrofit_design(net, Q=WEIGHTS["Q"], R=WEIGHTS["R"])
    kal = retrofit_design(net, noise_cov=noise_cov)
    return {"gains": {"zero": None, "conventional": lqr.gains, "retrofit": lqr.gains,
                      "retrofit_kalman": kal.gains},
            "local_poles": {"lqr": {k: g.abscissa for k, g in lqr.local.items()},
                            "kalman": {k: g.abscissa for k, g in kal.local.items()}},
            "gain_values": {"lqr": {k: np.asarray(v).tolist() for k, v in lqr.gains.items()},
                            "kalman": {k: np.asarray(v).tolist()
                                       for k, v in kal.gains.items()}}}


def model_checks(model: FeederModel, gains: dict[str, Any]) -> dict[str, Any]:
    """Assumption 1 (exact, brute force, structural certificate) and the designs'
    stability over every sub-network (brute force, as paper2020)."""
    net = model.network
    ex, bf = check_exact(net), check_brute_force(net)
    rep = verify_gains(net, gains["conventional"], designs=("zero", "conventional",
                                                             "retrofit"), method="brute")
    rep_k = verify_gains(net, gains["retrofit_kalman"], designs=("retrofit",),
                         method="brute")
    ver = {k: v.to_dict() for k, v in rep.results.items()}
    ver["retrofit_kalman"] = rep_k["retrofit"].to_dict()
    return {"N": net.N, "ids": list(net.ids),
            "assumption1": {"exact_holds": ex.holds, "exact_checked": ex.subsets_checked,
                            "brute_holds": bf.holds, "brute_checked": 2 ** net.N - 1,
                            "worst_abscissa": ex.worst_abscissa,
                            "certificate": model.structural_certificate()["holds"]},
            "verify": ver,
            "theorem_max_error": {"retrofit": rep["retrofit"].theorem_max_error,
                                  "retrofit_kalman": rep_k["retrofit"].theorem_max_error},
            "notes": list(model.notes), "warnings": list(getattr(model, "warnings", [])),
            "v_nominal": model.v_nominal.tolist(),
            "ratings_var": {c.id: c.rating_var for c in model.customers},
            "buses": {c.id: str(c.bus) for c in model.customers}}


def _split(gains: dict[str, Any], designs: tuple[str, ...]) -> list[tuple[Any, tuple[str, ...],
                                                                           dict[str, str]]]:
    """Calls of the library per gain set: the LQR designs in one (per-design gains),
    ``retrofit_kalman`` as ``retrofit`` with its own gains; with the renaming."""
    calls = []
    lqr = tuple(d for d in designs if d != "retrofit_kalman")
    if lqr:
        per = {d: gains[d] for d in lqr if d != "zero"}
        calls.append((per or None, lqr, {d: d for d in lqr}))
    if "retrofit_kalman" in designs:
        calls.append((gains["retrofit_kalman"], ("retrofit",),
                      {"retrofit": "retrofit_kalman"}))
    return calls


def isolation_section(models: dict[str, FeederModel], gains: dict[str, dict[str, Any]],
                      dt: float, out: Path) -> dict[str, Any]:
    """Noise-free isolation matrices (unit step on each vbar_i^2 in turn at 1 s) for
    every model and design, and one heat-map figure per model."""
    res: dict[str, Any] = {}
    for name, model in models.items():
        net = model.network
        per: dict[str, Any] = {}
        for g, ds, rename in _split(gains[name], DESIGNS):
            iso = isolate(net, g, ds, t_end=12.0, dt=dt, threshold=THRESHOLD)
            d = iso.to_dict()
            for lib, ours in rename.items():
                per[ours] = {k: d[k][lib] for k in ("matrix", "correct", "margin", "order",
                                                    "status")}
        per = {d: per[d] for d in DESIGNS}
        for d in DESIGNS:
            per[d]["all_correct"] = all(per[d]["correct"].values())
            ms = [m for m in per[d]["margin"].values() if m is not None]
            per[d]["min_margin_s"] = min(ms) if ms else None
        res[name] = {"designs": per, "files": _isolation_figure(name, net.ids, per, out)}
    return res


def _isolation_figure(name: str, ids: Any, per: dict[str, Any], out: Path) -> list[str]:
    from matplotlib.figure import Figure

    ids = list(ids)
    n = len(ids)
    fig = Figure(figsize=(3.2 * len(DESIGNS) + 1.0, 0.32 * n + 2.2), layout="constrained")
    axs = fig.subplots(1, len(DESIGNS), sharey=True)
    vals = [t for d in DESIGNS for row in per[d]["matrix"].values() for t in row.values()
            if t is not None]
    vmin, vmax = (min(vals), max(vals)) if vals else (0.0, 1.0)
    im = None
    for ax, d in zip(axs, DESIGNS, strict=True):
        M = np.full((n, n), np.nan)
        for i, a in enumerate(ids):
            for j, k in enumerate(ids):
                t = per[d]["matrix"][a][k]
                M[i, j] = np.nan if t is None else t
        im = ax.imshow(np.ma.masked_invalid(M), vmin=vmin, vmax=vmax, cmap="viridis_r")
        for i in range(n):
            for j in range(n):
                txt = "-" if not math.isfinite(M[i, j]) else f"{M[i, j]:.1f}"
                ax.text(j, i, txt, ha="center", va="center", fontsize=6 if n > 6 else 8,
                        color="w" if math.isfinite(M[i, j]) and M[i, j] > (vmin + vmax) / 2
                        else "k")
        ok = sum(per[d]["correct"].values())
        ax.set_title(f"{d}: {ok}/{n} correct", fontsize=9)
        ax.set_xticks(range(n), ids, rotation=90, fontsize=7)
        ax.set_yticks(range(n), ids, fontsize=7)
        ax.set_xlabel("detector")
    axs[0].set_ylabel("attacked subsystem")
    if im is not None:
        fig.colorbar(im, ax=list(axs), label="first alarm [s] (attack at 1 s; - none)",
                     shrink=0.8)
    fig.suptitle(f"{MODEL_TITLES[name]}: first-alarm times, noise-free, unit step on "
                 "vbar_i^2", fontsize=10)
    return _save(fig, out, f"fig_isolation_{name}")


def detection_section(models: dict[str, FeederModel], gains: dict[str, dict[str, Any]],
                      noise: dict[str, dict[str, Any]], dt: float, *, runs: int,
                      cal: float | None,
                      seed: int, out: Path) -> dict[str, Any]:
    """Delay at ``FAR`` false alarms/h under sensor and process noise, per model,
    design and test (``compare_designs(..., far=...)``, ``runs`` Monte Carlo runs,
    ``cal`` seconds of calibration, None: the default of 20 expected false alarms; the
    rates measured out of sample), and a bar chart."""
    res: dict[str, Any] = {"far_per_hour": FAR, "runs": runs,
                           "calibration_seconds": (default_calibration_seconds(FAR)
                                                   if cal is None else cal),
                           "dt": dt, "t_end": 8.0}
    for name, model in models.items():
        net = model.network
        att = ATTACKED[name]
        v_ref = next(c.v_ref_v for c in model.customers if c.id == att)
        amp = ATTACK_FRACTION * v_ref ** 2
        a = Attack(att, "r", 0, "step", amp, start=T_ATTACK)
        per: dict[str, Any] = {}
        notes: list[str] = []
        for g, ds, rename in _split(gains[name], DESIGNS):
            cmp = compare_designs(net, g, ds, attacks=[a], t_end=8.0, dt=dt,
                                  noise=noise[name]["noise"], far=FAR, runs=runs, seed=seed,
                                  threshold=THRESHOLD, calibration_seconds=cal, roc=True)
            notes += [n for n in cmp.notes if n not in notes]
            for lib, ours in rename.items():
                row = cmp.row(lib, att)
                gamma = float(row.gamma[att][0])
                per[ours] = {"gamma_var_per_v2": gamma,
                             "noiseless_detection_time_s": row.detection_time}
                for test, r in row.delay_at_far.items():
                    curve = row.roc[test]
                    p = curve.at(r.threshold)
                    fc = r.calibration
                    assert fc is not None
                    per[ours][test] = {"threshold": r.threshold,
                                       "false_alarms_per_hour_in_sample":
                                           fc.in_sample_per_hour,
                                       "false_alarms_per_hour_out_of_sample":
                                           fc.out_of_sample_per_hour,
                                       "far_ci95": list(fc.ci95),
                                       "far_calibration": fc.to_dict(),
                                       "median_delay_s": r.median_delay,
                                       "detected_fraction": r.detected_fraction,
                                       "roc": curve.to_dict(),
                                       "roc_at_threshold": {
                                           "false_alarms_per_hour": p.false_alarms_per_hour,
                                           "far_ci": list(p.far_ci),
                                           "detection_probability": p.detection_probability,
                                           "pd_ci": list(p.pd_ci)}}
        res[name] = {"attacked": att, "attack_v2": amp, "designs": {d: per[d] for d in DESIGNS},
                     "notes": notes, "fastest": fastest(per)}
    res["files"] = _delay_figure(res, out)
    return res


def _delay_figure(res: dict[str, Any], out: Path) -> list[str]:
    from matplotlib.figure import Figure

    fig = Figure(figsize=(4.2 * len(MODELS), 3.6), layout="constrained")
    axs = fig.subplots(1, len(MODELS), sharey=True)
    w = 0.8 / len(DESIGNS)
    for ax, name in zip(axs, MODELS, strict=True):
        per = res[name]["designs"]
        for k, d in enumerate(DESIGNS):
            ys = [per[d][t]["median_delay_s"] for t in FAR_TESTS]
            ys = [y if y is not None and math.isfinite(y) else 0.0 for y in ys]
            ax.bar(np.arange(len(FAR_TESTS)) + (k - (len(DESIGNS) - 1) / 2) * w, ys, w,
                   label=d)
        ax.set_xticks(range(len(FAR_TESTS)), FAR_TESTS)
        ax.set_title(f"{MODEL_TITLES[name]} (attack on {res[name]['attacked']})",
                     fontsize=9)
    axs[0].set_ylabel(f"median delay at {FAR:g} false alarm/h [s]")
    axs[-1].legend(fontsize=8)
    fig.suptitle(f"detection delay under sensor + process noise ({res['runs']} runs, "
                 f"{res['calibration_seconds']:g} s calibration; 0 = never detected)",
                 fontsize=10)
    return _save(fig, out, "fig_delay_at_far")


def _write(out: Path, r: dict[str, Any]) -> None:
    text = json.dumps(r, indent=1, default=float)
    tmp = out / "results.json.tmp"
    tmp.write_text(text)
    os.replace(tmp, out / "results.json")
    (out / "CLAIMS.md").write_text(claims_table(r))


def main(argv: list[str] | None = None) -> int:
    """Run the study: models and checks, isolation, detection at ``FAR``, the hooks.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 (the study reports what it finds; it has no failing verdict).
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="short run for CI")
    ap.add_argument("--out", type=Path, default=Path(__file__).parent / "out")
    ap.add_argument("--seed", type=int, default=2022)
    ap.add_argument("--runs", type=int, default=None,
                    help="Monte Carlo runs of the noise study (quick 3, full 20)")
    ap.add_argument("--calibration-seconds", type=float, default=None,
                    help="seconds of noise for each threshold (quick 120, full: the "
                         "default, 20 expected false alarms)")
    args = ap.parse_args(argv)
    warnings.simplefilter("ignore")
    out: Path = args.out
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.perf_counter()
    dt_iso = 0.01 if args.quick else 0.001
    dt_noise = 0.05 if args.quick else DT_REF
    models = build_models()
    noise = {k: noise_levels(m, dt_noise) for k, m in models.items()}
    designs = {k: design_gains(m, noise[k]["noise_cov"]) for k, m in models.items()}
    gains = {k: v["gains"] for k, v in designs.items()}
    r: dict[str, Any] = {
        "mode": "quick" if args.quick else "full", "dt_isolation": dt_iso,
        "dt_noise": dt_noise, "weights": WEIGHTS, "seed": args.seed,
        "noise_assumptions": {"dt_ref_s": DT_REF, "sensor_fraction_of_rating":
                              SENSOR_FRACTION, "process_fraction_of_rating_per_tau":
                              PROCESS_FRACTION, "attack_fraction_of_vref2": ATTACK_FRACTION},
        "case33_dg_buses": list(CASE33_DG_BUSES)}
    r["models"] = {}
    for k, m in models.items():
        r["models"][k] = model_checks(m, gains[k])
        r["models"][k]["local_poles"] = designs[k]["local_poles"]
        r["models"][k]["gains"] = designs[k]["gain_values"]
        r["models"][k]["noise"] = {key: noise[k][key] for key in
                                   ("intensity_y_var2_s", "intensity_x_var2_per_s", "noise")}
    runs = args.runs or (3 if args.quick else 20)
    cal = args.calibration_seconds or (120.0 if args.quick else None)
    if (runs, cal) != ((3, 120.0) if args.quick else (20, None)):
        r["mode"] += (f" (reduced: {runs} runs, "
                      f"{default_calibration_seconds(FAR) if cal is None else cal:g} s "
                      "calibration)")
    sec = {"setup": time.perf_counter() - t0}
    r["isolation"] = isolation_section(models, gains, dt_iso, out)
    sec["isolation"] = time.perf_counter() - t0 - sum(sec.values())
    r["detection"] = detection_section(models, gains, noise, dt_noise, runs=runs, cal=cal,
                                       seed=args.seed, out=out)
    sec["detection"] = time.perf_counter() - t0 - sum(sec.values())
    r["roc"] = {"horizon_s": 8.0 - T_ATTACK, "files": roc_figure(
        r["detection"], list(models), DESIGNS, MODEL_TITLES, out)}
    r["separation"] = separation_section(models, gains, ATTACKED, DESIGNS, dt_iso,
                                         threshold=THRESHOLD, split=_split,
                                         titles=MODEL_TITLES, out=out)
    sec["roc_and_separation"] = time.perf_counter() - t0 - sum(sec.values())
    r["seconds"] = time.perf_counter() - t0
    r["section_seconds"] = sec
    _write(out, r)
    print(claims_table(r))
    print(f"wrote {out}/results.json, CLAIMS.md and figures in {r['seconds']:.1f} s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
