"""The claims table of the detection2022 study (second module of ``run.py``).

:func:`claims_table` turns ``results.json`` (as a dict) into ``CLAIMS.md``: the abstract's
claims C1-C4 and the study's measured facts, each with what the paper says, what we find,
whether it reproduces (yes / no / partly / not testable) and why; then the delay table.
"""

from __future__ import annotations

import math
from typing import Any

DESIGNS = ("zero", "conventional", "retrofit", "retrofit_kalman")
TESTS = ("normalized", "chi2", "cusum")
TITLES = {"cigre_root_held": "CIGRE LV (R1 held)",
          "cigre_transformer": "CIGRE LV (transformer)",
          "case33bw_10dg": "case33bw (10 DGs)"}


def fastest(per: dict[str, Any]) -> dict[str, list[str]]:
    """Per test, the fastest designs of ``per`` (``{design: {test: {...}}}``): the
    largest fraction of runs detected within the horizon, then the smallest median delay
    of the detected runs (ties within 1e-9 s: all of them)."""
    out: dict[str, list[str]] = {}
    for test in TESTS:
        v = {d: (per[d][test]["detected_fraction"], per[d][test]["median_delay_s"])
             for d in DESIGNS}
        v = {d: (f, x) for d, (f, x) in v.items()
             if f > 0 and x is not None and math.isfinite(x)}
        if not v:
            out[test] = []
            continue
        f_best = max(f for f, _ in v.values())
        t_best = min(x for f, x in v.values() if f == f_best)
        out[test] = [d for d, (f, x) in v.items() if f == f_best and x <= t_best + 1e-9]
    return out


def _fmt(x: float | None, nd: int = 2) -> str:
    return "-" if x is None or not math.isfinite(x) else f"{x:.{nd}f}"


def _delay(p: dict[str, Any]) -> str:
    """``median (detected fraction)``, and with the ROC the detection probability at
    the calibrated threshold with its 95 % interval."""
    text = f"{_fmt(p['median_delay_s'])} ({_fmt(p['detected_fraction'])})"
    at = p.get("roc_at_threshold")
    if at is not None:
        lo, hi = at["pd_ci"]
        text += f" Pd {_fmt(at['detection_probability'])} [{_fmt(lo)}, {_fmt(hi)}]"
    if "false_alarms_per_hour_out_of_sample" in p:
        lo, hi = p["far_ci95"]
        text += (f" FAR {_fmt(p['false_alarms_per_hour_out_of_sample'])}/h "
                 f"[{_fmt(lo)}, {_fmt(hi)}]")
    return text


def _models(r: dict[str, Any]) -> list[str]:
    return list(r["models"])


def _unstable(r: dict[str, Any], design: str) -> dict[str, int]:
    return {m: int(r["models"][m]["verify"][design]["n_unstable"]) for m in _models(r)}


def _correct(r: dict[str, Any], m: str, d: str) -> str:
    c = r["isolation"][m]["designs"][d]["correct"]
    return f"{sum(c.values())}/{len(c)}"


def _row_c1(r: dict[str, Any]) -> tuple[str, ...]:
    ms = _models(r)
    unst = {d: _unstable(r, d) for d in ("retrofit", "retrofit_kalman")}
    stable = all(v == 0 for d in unst for v in unst[d].values())
    th = max(max(abs(x or 0.0) for x in r["models"][m]["theorem_max_error"].values())
             for m in ms)
    iso = all(r["isolation"][m]["designs"][d]["all_correct"] for m in ms
              for d in ("retrofit", "retrofit_kalman"))
    sub = ", ".join(f"{TITLES[m]} {2 ** r['models'][m]['N'] - 1}" for m in ms)
    found = ("retrofit (LQR / Kalman gains): unstable sub-networks "
             + ", ".join(f"{TITLES[m]} {unst['retrofit'][m]} / {unst['retrofit_kalman'][m]}"
                         for m in ms)
             + f" of all ({sub}); spectrum theorem error "
             f"{th:.1e}; noise-free isolation on the full network: "
             + "; ".join(f"{TITLES[m]} {_correct(r, m, 'retrofit')} (LQR), "
                         f"{_correct(r, m, 'retrofit_kalman')} (Kalman)" for m in ms))
    sep = _separation_summary(r, ("retrofit", "retrofit_kalman"))
    found += "; after the attacked DG is cut at its alarm (separate): " + sep["text"]
    verdict = "yes" if stable and iso and sep["ok"] else "partly" if stable and iso else "no"
    why = ("stability of the eq. 6 error on every sub-network holds by the spectrum "
           "theorem (local gains) under Assumption 1; isolation is correct on the "
           "connected network; after the cut the separated subunit still detects the "
           "continuing attack, the remaining observers are stable and no healthy test "
           "alarms (measured for one attacked DG per model, a noise-free unit step)")
    return ("C1: the detection unit keeps its detection and isolation capability under "
            "any disconnection and separation", "abstract: yes (retrofit-based design)",
            found, verdict, why)


def _row_c2(r: dict[str, Any]) -> tuple[str, ...]:
    unst = _unstable(r, "conventional")
    worst = {m: r["models"][m]["verify"]["conventional"]["worst_abscissa"] for m in unst}
    broke = any(v > 0 for v in unst.values())
    found = ("eq. 2 with the LQR gains: unstable sub-networks "
             + ", ".join(f"{TITLES[m]} {unst[m]} (worst abscissa {worst[m]:.3f} /s)"
                         for m in unst))
    signs = {m: all(h[0][0] < 0 for h in r["models"][m]["gains"]["lqr"].values())
             for m in unst}
    why = ("the 2020 study's argument: with y_i = q_g,i and diagonal gains the eq. 2 error "
           "matrix is -D (S + E), D positive diagonal, S + E symmetric; it can be broken "
           "only by positive-feedback gains (h_i > 0) on sub-networks cut upstream (that "
           "study found such gains on CIGRE). The LQR gains are negative feedback on "
           + ("every model" if all(signs.values()) else "some models") + ", and the brute "
           "force over every sub-network finds none unstable. The claim is about a "
           "possibility, which our benchmarks with these gains do not exhibit (no "
           "breaking search here)")
    if broke:
        why = "some sub-network of a model makes the conventional observer unstable"
    return ("C2: the conventional distributed observer can lose stability after a "
            "disconnection", "abstract: yes", found, "yes" if broke else "no (with these gains)",
            why)


def _separation_summary(r: dict[str, Any], designs: tuple[str, ...],
                        mode: str = "separate") -> dict[str, Any]:
    """Per model, for ``designs`` under ``mode``: the attacked test above the threshold
    at every sample after the cut, the remaining observers stable, no healthy alarm
    nor cut; a sentence and the verdict."""
    sep = r.get("separation", {})
    parts, ok = [], True
    for m in _models(r):
        if m not in sep:
            return {"ok": False, "text": "not measured"}
        for d in designs:
            c = sep[m]["designs"][d][mode]
            good = (c["still_detects"] is True and c["remaining_stable"] is True
                    and not c["healthy_alarms"] and not c["wrong_cuts"])
            ok &= good
            parts.append(f"{TITLES[m]} {d}: cut at {_fmt(c['cut_time'])} s, "
                         f"{100 * (c['attacked_fraction_above'] or 0):.0f} % of the samples "
                         f"after it above the threshold (final {_fmt(c['attacked_final'], 3)}, "
                         f"island DC-gain prediction {_fmt(c['attacked_predicted'], 3)}), "
                         f"subunit abscissa {_fmt(c['subunit_abscissa'], 3)} /s, remaining "
                         f"{'stable' if c['remaining_stable'] else 'NOT stable'}, healthy "
                         f"alarms {c['healthy_alarms'] or 'none'}")
    return {"ok": ok, "text": "; ".join(parts)}


def _row_c3(r: dict[str, Any]) -> tuple[str, ...]:
    designs = ("zero", "conventional", "retrofit", "retrofit_kalman")
    sep = _separation_summary(r, designs)
    uns = _separation_summary(r, designs, "unchanged")
    diff = []
    for m in _models(r):
        for d in designs:
            a = r["separation"][m]["designs"][d]
            fa, fb = a["separate"]["attacked_final"], a["unchanged"]["attacked_final"]
            if fa is not None and fb is not None and abs(fa - fb) > 1e-6 * max(abs(fa), 1):
                diff.append(f"{TITLES[m]} {d} ({fa:.4f} separate, {fb:.4f} unchanged)")
    why = ("the separated subunit is the local observer of the island with its design "
           "gain: its error matrix is A_j + H_j C_j (eq. 2) or has spectrum "
           "spec A_j U spec(A_j + H_j C_j) (retrofit), stable for these gains, and the "
           "continuing attack keeps its normalised residual at the island's DC gain over "
           "the network's (above 1 here). Not reconfiguring (unchanged) "
           + ("changes the attacked test's steady state only for " + ", ".join(diff)
              if diff else "changes nothing measurable")
           + ": with zero initial error and no reference change, the zero and retrofit "
           "observers send w_hat = 0, so the unreconfigured unit's model error never "
           "enters; unchanged: " + ("no healthy alarm either" if uns["ok"] else
                                    "see results.json"))
    return ("C3: the separated subunit of the disconnected subsystem keeps monitoring it",
            "abstract: yes", sep["text"], "yes" if sep["ok"] else "no", why)


def _row_c4(r: dict[str, Any]) -> tuple[str, ...]:
    ms = _models(r)
    a1 = {m: r["models"][m]["assumption1"] for m in ms}
    found = "; ".join(f"{TITLES[m]}: Assumption 1 exact {a1[m]['exact_holds']}, brute "
                      f"{a1[m]['brute_holds']} ({a1[m]['brute_checked']}), certificate "
                      f"{a1[m]['certificate']}, worst abscissa {a1[m]['worst_abscissa']:.3f}"
                      for m in ms)
    ok = all(a1[m]["exact_holds"] and a1[m]["brute_holds"] for m in ms)
    w = r["models"].get("case33bw_10dg", {}).get("warnings", [])
    why = ("the paper's benchmark and parameters are unknown to us; on our LV model "
           "(CIGRE, both variants) and on case33bw (an MV feeder, 12.66 kV) the "
           "method applies: Assumption 1 holds and every design stage runs"
           if ok else "Assumption 1 fails on some model (see results.json); not tuned")
    if w:
        why += (f"; case33bw: {len(w)} DGs' nominal reactive output exceeds the default "
                "rating (the inverter would saturate; the linear model ignores it, "
                "reported, not tuned)")
    return ("C4: application to LV distribution networks with DGs, on a benchmark network",
            "abstract: yes", found, "partly" if ok else "no", why)


def _diag(r: dict[str, Any], m: str, d: str) -> float:
    """Median over the attacked subsystems of their own detector's first alarm (s)."""
    mat = r["isolation"][m]["designs"][d]["matrix"]
    ts = [mat[a][a] for a in mat if mat[a][a] is not None]
    return float(sorted(ts)[len(ts) // 2]) if ts else math.nan


def _iso_row(r: dict[str, Any]) -> tuple[str, ...]:
    ms = _models(r)
    parts = []
    for m in ms:
        per = r["isolation"][m]["designs"]
        parts.append(f"{TITLES[m]}: " + ", ".join(
            f"{d} {_correct(r, m, d)} ("
            + ("no wrong alarm" if per[d]["min_margin_s"] is None
               else f"min margin {_fmt(per[d]['min_margin_s'])} s") + ")"
            for d in DESIGNS))
    allc = {d: all(r["isolation"][m]["designs"][d]["all_correct"] for m in ms)
            for d in DESIGNS}
    good = [d for d in DESIGNS if allc[d]]
    none_wrong = all(v is None for m in ms for d in DESIGNS
                     for v in r["isolation"][m]["designs"][d]["margin"].values())
    diag = {m: {d: _diag(r, m, d) for d in DESIGNS} for m in ms}
    speed = "; ".join(f"{TITLES[m]}: " + ", ".join(f"{d} {_fmt(diag[m][d])}" for d in DESIGNS)
                      for m in ms)
    held = r["isolation"].get("cigre_root_held", {}).get("designs", {})
    check = ""
    if held:
        check = (". Cross-check with the paper2020 study (dt 0.001 s: H_i = 0 3.79 s, "
                 "retrofit 2.99 s for dg4): here " + ", ".join(
                     f"{d} {_fmt(held[d]['matrix']['dg4']['dg4'])} s"
                     for d in ("zero", "retrofit")))
    parts.append("median noise-free first alarm of the attacked detector [s]: " + speed)
    return ("(ours) which design isolates correctly (noise-free, unit step on each "
            "vbar_i^2, normalised test at 0.95)", "not in the abstract",
            "; ".join(parts), "our finding",
            f"isolate correctly on every model and attack: {', '.join(good) or 'none'}"
            + ("; no healthy detector alarms at all (its normalised statistic stays below "
               "the threshold), so noise-free isolation does not tell the designs apart"
               if none_wrong else "; margin = first wrong alarm minus the attacked "
               "subsystem's alarm") + check)


def _fast_row(r: dict[str, Any]) -> tuple[str, ...]:
    det = r["detection"]
    ms = _models(r)
    parts = [f"{TITLES[m]}: " + ", ".join(f"{t} {'/'.join(det[m]['fastest'][t]) or '-'}"
                                          for t in TESTS) for m in ms]
    zero_best = {m: all("zero" in det[m]["fastest"][t] for t in TESTS) for m in ms}
    return ("(ours; paper2020 study: H_i = 0 fastest under noise on CIGRE) the fastest "
            f"design at {det['far_per_hour']:g} false alarm/h", "not in the abstract",
            "fastest per test: " + "; ".join(parts),
            "our finding",
            "H_i = 0 fastest in every test on: "
            + (", ".join(TITLES[m] for m in ms if zero_best[m]) or "none")
            + ". Under noise the residual's DC gain gamma (the signal) matters, not the "
            "noiseless normalised crossing. Ranked by the fraction of runs detected "
            "within the horizon (7 s after the attack), then the median delay of the "
            f"detected runs; {det['runs']} runs, {det['calibration_seconds']:g} s of "
            "calibration")


def _kalman_row(r: dict[str, Any]) -> tuple[str, ...]:
    det = r["detection"]
    ms = _models(r)
    na = r["noise_assumptions"]
    ratio = (na["process_fraction_of_rating_per_tau"] / na["sensor_fraction_of_rating"]) ** 2
    parts, changed, gam = [], [], []
    for m in ms:
        per = det[m]["designs"]
        gam.append(f"{TITLES[m]} {per['retrofit']['gamma_var_per_v2']:.3g} -> "
                   f"{per['retrofit_kalman']['gamma_var_per_v2']:.3g}")
        diffs = [f"{t} {_delay(per['retrofit'][t])} -> {_delay(per['retrofit_kalman'][t])}"
                 for t in TESTS]
        pk = r["models"][m]["local_poles"]
        parts.append(f"{TITLES[m]}: " + ", ".join(diffs) + " (local poles LQR "
                     f"{_fmt(min(pk['lqr'].values()))}..{_fmt(max(pk['lqr'].values()))}, "
                     f"Kalman {_fmt(min(pk['kalman'].values()))}.."
                     f"{_fmt(max(pk['kalman'].values()))} /s)")
        if any("retrofit_kalman" in det[m]["fastest"][t] for t in TESTS):
            changed.append(TITLES[m])
    return ("(ours) do the noise-aware (Kalman-Bucy) local gains change which design is "
            "fastest", "not in the abstract",
            "retrofit LQR -> Kalman median delay in s (detected fraction): "
            + "; ".join(parts), "our finding",
            ("the Kalman retrofit is (among) the fastest in some test on: " + ", ".join(changed))
            if changed else "no: the Kalman gains are not the fastest in any test on any "
            f"model. With a process noise intensity {ratio:g} times the sensor's (per unit "
            "of rating, tau = 1 s) they give other local poles than the LQR gains, and "
            "the residual's DC gain gamma (the signal against the same noise) changes: "
            + "; ".join(gam) + " (var per V^2). Kalman gains minimise the "
            "state-estimation error, not the detection delay. Noise-free, the Kalman "
            "retrofit crosses the normalised threshold earliest (median first alarm "
            + ", ".join(f"{TITLES[m]} {_fmt(_diag(r, m, 'retrofit_kalman'))} s against "
                        f"{_fmt(_diag(r, m, 'retrofit'))} s with LQR gains" for m in ms)
            + "): the noiseless ranking is reversed under noise")


def _delay_table(r: dict[str, Any]) -> list[str]:
    det = r["detection"]
    lines = ["", f"Median delay [s] at {det['far_per_hour']:g} false alarm/h "
             f"(detected fraction; {det['runs']} runs, {det['calibration_seconds']:g} s "
             f"calibration, dt = {det['dt']:g} s; Pd: the ROC's detection probability at "
             "the calibrated threshold, a run in alarm at the attack start counted as "
             "detected, with its 95 % Wilson interval; FAR: the false-alarm rate at that "
             "threshold measured out of sample, on as much independent noise again, with "
             "its 95 % interval):", "",
             "| model | design | gamma | " + " | ".join(TESTS) + " |",
             "|---|---|---|" + "---|" * len(TESTS)]
    for m in _models(r):
        for d in DESIGNS:
            p = det[m]["designs"][d]
            cells = [_delay(p[t]) for t in TESTS]
            lines.append(f"| {TITLES[m]} | {d} | {p['gamma_var_per_v2']:.3g} | "
                         + " | ".join(cells) + " |")
    return lines


def claims_table(r: dict[str, Any]) -> str:
    """The Markdown claims table of the study's results ``r``."""
    rows = [_row_c1(r), _row_c2(r), _row_c3(r), _row_c4(r), _iso_row(r), _fast_row(r),
            _kalman_row(r)]
    lines = [f"# Claims of the 2022 paper and what this study finds ({r['mode']} run)", "",
             "Only the abstract of Sasahara, Ishizaki, Imura, Sandberg (IEEE TCST 30(4), "
             "2022; arXiv 2009.11205) was available: C1-C4 are its claims; the models, "
             "parameters, noise, attacks and tests are our natural version (see run.py).",
             "", "| claim | paper says | we find | reproduces | why |",
             "|---|---|---|---|---|"]
    for c in rows:
        lines.append("| " + " | ".join(str(x).replace("|", "/") for x in c) + " |")
    lines += _delay_table(r)
    na = r["noise_assumptions"]
    lines += ["", "Noise (assumptions): per DG i, sensor noise on q_g,i of per-sample "
              f"standard deviation {100 * na['sensor_fraction_of_rating']:g} % of its rating "
              f"at dt = {na['dt_ref_s']:g} s, process noise on q_g,i' of "
              f"{100 * na['process_fraction_of_rating_per_tau']:g} % of rating / tau at the "
              "same dt (the same intensities at every dt); Kalman-Bucy gains from these "
              "intensities. Attack for the noise runs: a step of "
              f"{na['attack_fraction_of_vref2']:g} v_ref^2 on the attacked DG's vbar^2 at "
              "1 s. ROC curves (detection probability within "
              f"{r.get('roc', {}).get('horizon_s', math.nan):g} s of the attack against "
              "false alarms per hour, every test and design, from the same Monte Carlo "
              "runs): fig_roc; the probability at the calibrated threshold is in the "
              "table above."]
    return "\n".join(lines) + "\n"
