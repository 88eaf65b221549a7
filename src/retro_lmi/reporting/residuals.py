"""The residual section: a unit step attack on each of the first subsystems in turn,
the attacked subsystem's normalised residual per design, its detection delay and its
DC gain ``||gamma_i||``, within the figure budget.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..exceptions import BadInputError
from ..system import Network
from .cost import FIGURE_KNOB, over_budget
from .options import (
    ATTACK_START_S,
    DT_S,
    RESIDUAL_MAX_SUBSYSTEMS,
    RUN_SECONDS_PER_STEP_STATE2,
    SOLVE_SECONDS_PER_CUBE,
    THRESHOLD,
)
from .results import DesignRow, FloatArray, ResidualRow
from .text import error_text

__all__ = ["residuals_section"]


def _attack_for(network: Network, sid: str) -> Any:
    from ..timedomain.attacks import Attack

    s = network[sid]
    if s.m > 0:
        return Attack(sid, "r", 0, "step", 1.0, start=ATTACK_START_S)
    if s.l > 0:
        return Attack(sid, "y", 0, "step", 1.0, start=ATTACK_START_S)
    return None


#: The horizon after the attack: this many time constants of the slowest plant mode ...
HORIZON_TIME_CONSTANTS = 6.0
#: ... within these bounds (s); a fixed length when the plant's decay is unknown.
HORIZON_MIN_S, HORIZON_MAX_S, HORIZON_DEFAULT_S = 5.0, 40.0, 10.0


def _horizon(rows: Sequence[DesignRow]) -> tuple[float, str]:
    """The simulation end: attack start plus :data:`HORIZON_TIME_CONSTANTS` time
    constants of the slowest full-network plant mode (the zero design's verified
    full-network abscissa), clipped, and the sentence saying how it was chosen."""
    alpha = next((r.full_abscissa for r in rows if r.name == "zero"), None)
    start = f"the attack starts at t = {ATTACK_START_S:g} s and "
    if alpha is not None and math.isfinite(alpha) and alpha < 0:
        raw = HORIZON_TIME_CONSTANTS / -alpha
        length = float(np.clip(raw, HORIZON_MIN_S, HORIZON_MAX_S))
        clip = ("" if length == raw else
                f", raised to the {HORIZON_MIN_S:g} s minimum" if length > raw else
                f", cut to the {HORIZON_MAX_S:g} s maximum")
        return ATTACK_START_S + length, (
            f"{start}the run lasts {HORIZON_TIME_CONSTANTS:g} time constants of the "
            f"plant's slowest full-network mode ({HORIZON_TIME_CONSTANTS:g} / {-alpha:.4g} "
            f"= {raw:.4g} s, from the zero design's full-network abscissa {alpha:.4g}"
            f"{clip}), so that the residuals settle near their DC values")
    return ATTACK_START_S + HORIZON_DEFAULT_S, (
        f"{start}the run lasts a fixed {HORIZON_DEFAULT_S:g} s: the full network's plant "
        "is unstable or its stability was not verified, so there is no time constant to "
        "scale it by")


def residuals_section(network: Network, rows: Sequence[DesignRow], budget: float
                      ) -> tuple[dict[str, Any], bytes | None]:
    """Simulate a unit step attack on each of the first subsystems, for every design
    with gains, and detect it with the normalised threshold test.

    Parameters
    ----------
    network : Network
    rows : sequence of DesignRow
        The design rows (the zero design's full-network abscissa sets the horizon).
    budget : float
        Seconds for the simulations (the figure budget).

    Returns
    -------
    info : dict
        ``rows`` (list of ResidualRow), ``designs`` (the delay table's columns),
        ``plotted`` (designs drawn in some panel), ``panels`` (``{attacked id: designs
        drawn}``), ``left_out`` (``{design: attacked ids whose panel lacks it}``),
        ``figure_reasons`` (why each is left out), ``t_end``, ``horizon_reason``,
        ``dt``, ``threshold``, ``attack_start``, ``predicted_seconds_per_attack``,
        ``notes`` (subsystems not attacked) and ``limits`` (attacks left out: why and
        how to run them).
    png : bytes or None
        Every design's residual, one panel per attack (None when nothing was
        simulated).
    """
    from ..timedomain.detect import (
        NormalizedThreshold,
        detection_times,
        residual_dc_gain,
        residual_slices,
    )
    from ..timedomain.simulate import Simulator

    t_end, horizon_reason = _horizon(rows)
    slices = residual_slices(network)
    notes: list[str] = []
    limits: list[str] = []
    plant = next((r.full_abscissa for r in rows if r.name == "zero"), None)
    n_states = network.dims["n"]
    step = network.dt if network.dt is not None else DT_S   # a discrete network's period
    steps = round(t_end / step) + 1
    sims: dict[str, Any] = {}
    no_gain: dict[str, str] = {}
    per_attack = 0.0
    for r in rows:
        if r.gains is None:
            continue
        full = r.full_abscissa
        sims[r.name] = Simulator(network, r.gains, design=r.name, dt=step)
        # verified unstable: no DC gain; unknown (not verified: None, ill-posed: NaN):
        # residual_dc_gain decides, block by block
        if plant is not None and full is not None and (plant >= 0 or full >= 0):
            which = "plant is" if plant >= 0 else "error dynamics are"
            no_gain[r.name] = (f"no DC gain: the full network's {which} unstable "
                               f"(abscissa {max(plant, full):.4g})")
            continue
        nz = n_states * (3 if r.name == "retrofit" else 2)
        # the DC gain (a solve; its stability test is block by block) and the steps
        per_attack += SOLVE_SECONDS_PER_CUBE * nz ** 3 + \
            RUN_SECONDS_PER_STEP_STATE2 * steps * nz ** 2
    candidates = [sid for sid in network.ids if _attack_for(network, sid) is not None]
    for sid in network.ids:
        if sid not in candidates:
            notes.append(f"{sid} not attacked: it has no reference and no measurement (there "
                         "is no input to attack)")
    if not sims:
        candidates = []
    n_fit = len(candidates) if per_attack <= 0 else int(budget // per_attack)
    n_targets = min(RESIDUAL_MAX_SUBSYSTEMS, len(candidates), n_fit)
    targets = candidates[:n_targets]
    how = ("; simulate any other subsystem with retro-lmi simulate SYSTEM GAINS --attack "
           "ID:r[0]:step:1@1")
    if n_targets < min(RESIDUAL_MAX_SUBSYSTEMS, len(candidates)):
        limits.append(over_budget(
            f"time bound: attacks on {n_targets} of {len(candidates)} subsystems; one attack "
            f"on every design", per_attack, budget, knob=FIGURE_KNOB))
    elif len(candidates) > n_targets:
        limits.append(f"attacks on the first {n_targets} of {len(candidates)} subsystems only "
                      f"(a report shows at most {RESIDUAL_MAX_SUBSYSTEMS}, to stay readable)"
                      + how)
    table: list[ResidualRow] = []
    curves: dict[str, dict[str, tuple[FloatArray, FloatArray, float | None]]] = {}
    for sid in targets:
        attack = _attack_for(network, sid)
        rr = ResidualRow(sid, attack.label)
        curves[sid] = {}
        for name, sim in sims.items():
            if name in no_gain:
                rr.errors[name], rr.delay[name], rr.gamma[name] = no_gain[name], None, None
                continue
            try:
                gamma = residual_dc_gain(sim, attack)[sid]
            except BadInputError as exc:  # its answer "no DC gain" (unstable or undecided)
                rr.errors[name], rr.delay[name], rr.gamma[name] = error_text(exc), None, None
                continue
            res = sim.run(t_end, attacks=[attack])
            g = float(np.linalg.norm(gamma))
            rr.gamma[name] = g
            if not g > 0:
                rr.errors[name] = "the residual cannot see this attack (gamma = 0)"
                rr.delay[name] = None
                continue
            det = NormalizedThreshold({sid: slices[sid]}, {sid: gamma}, THRESHOLD)
            t_det = detection_times(res, det, after=attack.start)[sid]
            delay = float(t_det - attack.start) if math.isfinite(t_det) else None
            rr.delay[name] = delay
            stat = det.statistic(res.residual, step)[:, 0]
            curves[sid][name] = (res.t, stat, None if delay is None else float(t_det))
        table.append(rr)
    designs = list(sims)
    shown = [sid for sid in curves if curves[sid]]
    # every design of the delay table is drawn in every panel, or the reason is given
    left_out: dict[str, list[str]] = {}
    reasons: list[str] = []
    for rr in table:
        if rr.subsystem not in shown:
            reasons.append(f"no panel for the attack on {rr.subsystem}: no design's residual "
                           "could be normalised (see the delay table)")
            continue
        for name in designs:
            if name not in curves[rr.subsystem]:
                left_out.setdefault(name, []).append(rr.subsystem)
                reasons.append(f"{name} not drawn for the attack on {rr.subsystem}: "
                               f"{rr.errors.get(name, 'no curve')}")
    info = {
        "rows": table,
        "designs": designs,
        "plotted": [d for d in designs if any(d in curves[sid] for sid in shown)],
        "panels": {sid: [d for d in designs if d in curves[sid]] for sid in shown},
        "left_out": left_out,
        "figure_reasons": reasons,
        "t_end": t_end,
        "horizon_reason": horizon_reason,
        "dt": step,
        "time_base": network.time_base,
        "threshold": THRESHOLD,
        "attack_start": ATTACK_START_S,
        "predicted_seconds_per_attack": per_attack,
        "notes": notes,
        "limits": limits,
    }
    if not shown:
        return info, None
    from ..plotting import figure_png, plot_attack_residuals

    labels = {r.subsystem: r.attack for r in table}
    fig = plot_attack_residuals({sid: curves[sid] for sid in shown}, labels,
                                threshold=THRESHOLD, attack_start=ATTACK_START_S,
                                designs=designs)
    return info, figure_png(fig)
