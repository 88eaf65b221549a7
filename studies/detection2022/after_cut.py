"""ROC curves and separation after a cut: the third module of the detection2022 study.

* :func:`roc_figure` draws the ROC curves that ``detection_section`` measured
  (``compare_designs(..., roc=True)``: the same Monte Carlo runs as the delays at the
  false-alarm rate, so the calibrated point of each curve is the delay table's).
* :func:`separation_section` cuts the attacked DG at its own alarm while its attack
  continues and compares the two reconfigurations of the detection unit
  (:func:`retro_lmi.timedomain.separation.separation_report`): ``separate`` (the follow-up paper's
  reconfiguration as its abstract describes it: the subunit of the cut DG keeps
  monitoring its island, the others run on the remaining network) and ``unchanged``
  (the detection unit is not told of the cut). Claim C3 is "the separated subunit still
  detects the continuing attack, and the remaining observers stay stable".
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from retro_lmi.grids import FeederModel
from retro_lmi.timedomain.compare import compare_designs
from retro_lmi.timedomain.separation import separation_report

TESTS = ("normalized", "chi2", "cusum")


def _save(fig: Any, out: Path, name: str) -> list[str]:
    files = []
    for ext in ("png", "pdf"):
        p = out / f"{name}.{ext}"
        fig.savefig(p, dpi=150)
        files.append(str(p))
    return files


def roc_figure(detection: dict[str, Any], models: list[str], designs: tuple[str, ...],
               titles: dict[str, str], out: Path) -> list[str]:
    """One panel per (model, test): detection probability within the horizon against
    false alarms per hour (log axis), one line per design through the thresholds with
    false alarms in the calibration; thresholds with none are open ``<`` markers at
    the Garwood upper bound (the calibration cannot resolve lower rates); the
    calibrated threshold is starred."""
    from matplotlib.figure import Figure

    fig = Figure(figsize=(3.4 * len(TESTS), 2.8 * len(models)), layout="constrained")
    axs = np.atleast_2d(fig.subplots(len(models), len(TESTS), sharey=True))
    for i, m in enumerate(models):
        for j, test in enumerate(TESTS):
            ax = axs[i, j]
            for k, d in enumerate(designs):
                entry = detection[m]["designs"][d][test]
                roc = entry["roc"]
                far = np.array(roc["false_alarms_per_hour"], dtype=float)
                hi = np.array([c[1] for c in roc["far_ci"]], dtype=float)
                pd = np.array(roc["detection_probability"], dtype=float)
                zero = np.array(roc["false_alarms"]) == 0
                order = np.argsort(np.array(roc["thresholds"], dtype=float))[::-1]
                seen = order[~zero[order]]      # by falling threshold: rising FAR
                line, = ax.plot(far[seen], pd[seen], "-o", lw=1.2, ms=2.5, label=d,
                                color=f"C{k}")
                # no false alarm in the calibration: only an upper bound ("<")
                ax.plot(hi[zero], pd[zero], "<", mfc="none", color=line.get_color(), ms=4)
                p = entry["roc_at_threshold"]
                none = p["false_alarms_per_hour"] == 0   # at its upper bound, open
                ax.plot([p["far_ci"][1] if none else p["false_alarms_per_hour"]],
                        [p["detection_probability"]], "*", color=line.get_color(), ms=9,
                        mfc="none" if none else line.get_color())
            ax.set_xscale("log")
            ax.set_ylim(-0.03, 1.03)
            ax.grid(alpha=0.3)
            if i == 0:
                ax.set_title(test, fontsize=9)
            if i == len(models) - 1:
                ax.set_xlabel("false alarms per hour")
            if j == 0:
                ax.set_ylabel(f"{titles[m]}\nP(detect within horizon)", fontsize=8)
    axs[0, -1].legend(fontsize=7)
    fig.suptitle("ROC of the attacked DG's test\nstar: the threshold calibrated for the "
                 "delay table's false-alarm rate; <: no false alarm in the calibration "
                 "(drawn at the 95 % upper bound)", fontsize=8)
    return _save(fig, out, "fig_roc")


def separation_section(models: dict[str, FeederModel], gains: dict[str, dict[str, Any]],
                       attacked: dict[str, str], designs: tuple[str, ...], dt: float, *,
                       threshold: float, split: Any, titles: dict[str, str],
                       out: Path) -> dict[str, Any]:
    """Cut the attacked DG at its own alarm (a unit step on its vbar^2 at 1 s that
    continues) and compare ``separate`` with ``unchanged`` for every design: (a) the
    separated subunit's error abscissa on the island, (b) the remaining observers'
    stability, (c) whether the attacked DG's test stays above the threshold after the
    cut, (d) false alarms and cuts of healthy DGs; one figure of the attacked DG's
    normalised statistic on the CIGRE feeder (R1 held)."""
    res: dict[str, Any] = {"t_end": 12.0, "dt": dt, "threshold": threshold,
                           "attack": "unit step on vbar_j^2 at 1 s, continuing; cut at "
                           "the alarm of each DG's own test"}
    for name, model in models.items():
        net = model.network
        att = f"{attacked[name]}:r[0]:step:1@1"
        per: dict[str, Any] = {}
        for g, ds, rename in split(gains[name], designs):
            rep = separation_report(net, g, att, ds, t_end=12.0, dt=dt, threshold=threshold)
            for c in rep.cases:
                per.setdefault(rename[c.design], {})[c.after_cut] = c.to_dict()
        res[name] = {"attacked": attacked[name], "designs": {d: per[d] for d in designs}}
    first = next(iter(models))
    res["files"] = _separation_figure(models[first], gains[first], attacked[first],
                                      designs, dt, threshold, split, titles[first], out)
    return res


def _separation_figure(model: FeederModel, gains: dict[str, Any], att: str,
                       designs: tuple[str, ...], dt: float, threshold: float, split: Any,
                       title: str, out: Path) -> list[str]:
    """The attacked DG's normalised statistic (top) and the largest healthy one
    (bottom) per design, both reconfigurations, cut at the alarm."""
    from matplotlib.figure import Figure

    net = model.network
    fig = Figure(figsize=(3.3 * len(designs), 4.6), layout="constrained")
    axs = fig.subplots(2, len(designs), sharex=True, squeeze=False)
    col = {d: k for k, d in enumerate(designs)}
    for g, ds, rename in split(gains, designs):
        for mode, style in (("separate", "-"), ("unchanged", "--")):
            cmp = compare_designs(net, g, ds, attacks=[f"{att}:r[0]:step:1@1"], t_end=12.0,
                                  dt=dt, threshold=threshold, auto_disconnect=True,
                                  keep_results=True, after_cut=mode, nominal=False)
            for row in cmp.rows:
                res = row.result
                assert res is not None
                k = col[rename[row.design]]
                stat = {sid: np.linalg.norm(res.residual_of(sid), axis=1)
                        / float(np.linalg.norm(row.gamma[sid])) for sid in net.ids}
                axs[0, k].plot(res.t, stat[att], style, lw=1.1, label=mode)
                healthy = np.max([stat[s] for s in net.ids if s != att], axis=0)
                axs[1, k].plot(res.t, healthy, style, lw=1.1, label=mode)
                cut = row.alarms.get(att)
                if cut is not None and math.isfinite(cut):
                    for ax in axs[:, k]:
                        ax.axvline(cut, color="0.6", lw=0.8)
    for k, d in enumerate(designs):
        axs[0, k].set_title(d, fontsize=9)
        for ax in axs[:, k]:
            ax.axhline(threshold, color="r", lw=0.8, ls=":")
            ax.grid(alpha=0.3)
        axs[1, k].set_xlabel("t [s]")
    axs[0, 0].set_ylabel(f"{att}: ||eps|| / ||gamma||", fontsize=8)
    axs[1, 0].set_ylabel("largest healthy DG", fontsize=8)
    axs[0, -1].legend(fontsize=7)
    fig.suptitle(f"{title}: {att} attacked (unit step at 1 s, continuing) and cut at its "
                 "alarm (grey); separate vs unchanged detection unit", fontsize=9)
    return _save(fig, out, "fig_separation")
