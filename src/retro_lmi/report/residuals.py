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
from .cost import over_budget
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
    from ..attacks import Attack

    s = network[sid]
    if s.m > 0:
        return Attack(sid, "r", 0, "step", 1.0, start=ATTACK_START_S)
    if s.l > 0:
        return Attack(sid, "y", 0, "step", 1.0, start=ATTACK_START_S)
    return None


def _horizon(rows: Sequence[DesignRow]) -> tuple[float, str | None]:
    """Attack start plus about six time constants of the slowest full-network mode (the
    zero design's verified full-network abscissa), and a note when it is unknown."""
    alpha = next((r.full_abscissa for r in rows if r.name == "zero"), None)
    if alpha is not None and math.isfinite(alpha) and alpha < 0:
        return ATTACK_START_S + float(np.clip(6.0 / -alpha, 5.0, 40.0)), None
    return ATTACK_START_S + 10.0, ("horizon 10 s after the attack: the full network is "
                                   "unstable, or its stability was not verified")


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
        ``rows`` (list of ResidualRow), ``designs``, ``plotted``, ``t_end``, ``dt``,
        ``threshold``, ``attack_start``, ``predicted_seconds_per_attack``, ``notes``.
    png : bytes or None
        The zero and retrofit observers' residuals (None when neither was simulated).
    """
    from ..detect import NormalizedThreshold, detection_times, residual_dc_gain, residual_slices
    from ..simulate import Simulator

    t_end, horizon_note = _horizon(rows)
    slices = residual_slices(network)
    notes: list[str] = [horizon_note] if horizon_note else []
    plant = next((r.full_abscissa for r in rows if r.name == "zero"), None)
    n_states = network.dims["n"]
    steps = round(t_end / DT_S) + 1
    sims: dict[str, Any] = {}
    no_gain: dict[str, str] = {}
    per_attack = 0.0
    for r in rows:
        if r.gains is None:
            continue
        full = r.full_abscissa
        sims[r.name] = Simulator(network, r.gains, design=r.name, dt=DT_S)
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
            notes.append(f"{sid}: no reference and no measurement to attack")
    if not sims:
        candidates = []
    n_fit = len(candidates) if per_attack <= 0 else int(budget // per_attack)
    n_targets = min(RESIDUAL_MAX_SUBSYSTEMS, len(candidates), n_fit)
    targets = candidates[:n_targets]
    if n_targets < min(RESIDUAL_MAX_SUBSYSTEMS, len(candidates)):
        notes.append(over_budget(
            f"time bound: attacks on {n_targets} of {len(candidates)} subsystems; one attack "
            f"on every design", per_attack, budget))
    elif len(candidates) > n_targets:
        notes.append(f"attacks on the first {n_targets} of {len(candidates)} subsystems only")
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
            stat = det.statistic(res.residual, DT_S)[:, 0]
            curves[sid][name] = (res.t, stat, None if delay is None else float(t_det))
        table.append(rr)
    info = {
        "rows": table,
        "designs": list(sims),
        "plotted": [d for d in ("zero", "retrofit") if d in sims],
        "t_end": t_end,
        "dt": DT_S,
        "threshold": THRESHOLD,
        "attack_start": ATTACK_START_S,
        "predicted_seconds_per_attack": per_attack,
        "notes": notes,
    }
    shown = [sid for sid in curves if any(d in curves[sid] for d in ("zero", "retrofit"))]
    if not shown:
        return info, None
    from ..plotting import figure_png, plot_attack_residuals

    labels = {r.subsystem: r.attack for r in table}
    fig = plot_attack_residuals({sid: curves[sid] for sid in shown}, labels,
                                threshold=THRESHOLD, attack_start=ATTACK_START_S)
    return info, figure_png(fig)
