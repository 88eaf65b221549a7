r"""Exact input terms of one step: held inputs, ramps (first-order hold) and sines
(a rotation block), all from one augmented matrix exponential.

Derivation
----------
Over a step ``[t_k, t_k + h]`` the joint system ``z' = F z + G u`` gives exactly

    z_{k+1} = Phi z_k + int_0^h exp(F (h - s)) G u(t_k + s) ds,     Phi = exp(F h).

The time grid holds every event and attack breakpoint, so inside a step each input
column is one of:

* **constant** (references set by events, steps, pulses, ``array`` samples — an
  ``array`` attack is piecewise constant by its definition, ``values[k]`` on
  ``[start + times[k], start + times[k+1])``, so the hold is its exact integral — and
  the noise, which is *defined* as held over the step): the term is ``Gam0 u_k`` with
  ``Gam0 = int_0^h exp(F (h - s)) ds G``;
* **linear** (a ramp, possibly on top of constant pieces):
  ``u(t_k + s) = u_k + sigma_k s`` for ``0 <= s < h``, where
  ``sigma_k = (u_{k+1}^- - u_k) / h`` is the sum of the slopes of the ramps running on
  the step and ``u_{k+1}^-`` the left limit at ``t_{k+1}`` (a step that jumps at
  ``t_{k+1}`` is not in it, so steps stay exact). The term is
  ``Gam0 u_k + Gam1 sigma_k`` with ``Gam1 = int_0^h exp(F (h - s)) s ds G``: the
  first-order hold, exact for piecewise-linear inputs;
* **sinusoidal** ``u(t) = a sin(w (t - t0))`` for ``t >= t0`` (``t0`` is a grid
  point): with ``theta_k = w (t_k - t0)``,
  ``sin(theta_k + w s) = sin(theta_k) cos(w s) + cos(theta_k) sin(w s)``, so the term is
  ``P S_k + Q C_k`` with ``S_k = a sin(theta_k)``, ``C_k = a cos(theta_k)`` (zero
  before ``t0``) and ``P, Q = int_0^h exp(F (h - s)) G_c {cos, sin}(w s) ds``: one pair
  per distinct (column, frequency).

All of ``Phi``, ``Gam0``, ``Gam1`` (per ramp column), ``P`` and ``Q`` (per sine pair)
are blocks of one exponential (Van Loan). With the columns ordered
``[z (nz) | u (nc) | ramp aux (nr) | sine aux (2 ns)]``,

    M = [[F h, G h,  0,   G_c h e1^T ...],
         [0,   0,    E_r, 0          ...],      E_r: 1 at (column of ramp r, aux r)
         [0,   0,    0,   0          ...],
         [0,   0,    0,   Omega h    ...]],     Omega = [[0, w], [-w, 0]] per pair

``exp(M)`` has ``Phi`` top left, ``Gam0`` in the ``u`` columns, ``Gam1 / h`` in each
ramp column (for ``[[A, B, 0], [0, 0, I], [0, 0, 0]]`` the (1, 3) block of the
exponential is ``int_0^1 exp(A (1 - tau)) B tau d tau``; with ``A = F h``, ``B = G h``,
``tau = s / h`` this is ``Gam1 / h``) and ``[P, Q]`` in each sine pair's two columns
(``e1^T exp(Omega s) = [cos(w s), sin(w s)]``). The extra blocks do not change the
``Phi`` and ``Gam0`` blocks (the ``u`` rows of ``M`` only feed the ramp columns).

The simulator keeps one product per row block: the per-step row is
``[u_k | sigma_k | S_k, C_k ...]`` and the step matrix ``[Gam0 | Gam1 | P - Gam0_c, Q
...]``. The stored ``u_k`` (it gives the outputs at ``t_k``, feedthrough included)
already holds the sine's sample ``S_k`` in column ``c``, which the ``Gam0_c`` term
would hold over the step; ``P - Gam0_c`` takes that back out.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..attacks import TIME_TOL, Attack
from .joint import JointMatrices, augmented_expm, discretise

__all__ = ["HOLD", "InputPlan", "discretise_exact", "input_plan", "step_inputs"]

FloatArray = NDArray[np.float64]


@dataclass(frozen=True)
class InputPlan:
    """Which input columns need more than the hold.

    Attributes
    ----------
    ramps : tuple of int
        Positions (in the run's input columns) that carry a ramp.
    sines : tuple of (int, float)
        Distinct ``(position, angular frequency)`` pairs that carry a sine.
    """

    ramps: tuple[int, ...] = ()
    sines: tuple[tuple[int, float], ...] = ()

    @property
    def width(self) -> int:
        """Extra per-step values: one per ramp column, two per sine pair."""
        return len(self.ramps) + 2 * len(self.sines)


#: No ramps and no sines: every input column is held over the step.
HOLD = InputPlan()


def input_plan(attacks: Sequence[Attack], positions: Sequence[int]) -> InputPlan:
    """The ramp columns and sine pairs of a run.

    Parameters
    ----------
    attacks : sequence of Attack
    positions : sequence of int
        The input-column position of each attack (same order).

    Returns
    -------
    InputPlan

    Examples
    --------
    >>> from retro_lmi.timedomain.attacks import parse_attack
    >>> input_plan([parse_attack("s1:y[0]:ramp:1@0"), parse_attack("s1:x[0]:sin:1,2@0"),
    ...             parse_attack("s1:x[0]:sin:3,2@1")], [4, 2, 2])
    InputPlan(ramps=(4,), sines=((2, 2.0),))
    """
    ramps = sorted({p for a, p in zip(attacks, positions, strict=True) if a.kind == "ramp"})
    sines = sorted({(p, float(a.freq)) for a, p in zip(attacks, positions, strict=True)
                    if a.kind == "sin"})
    return InputPlan(tuple(ramps), tuple(sines))


def step_inputs(plan: InputPlan, attacks: Sequence[Attack], positions: Sequence[int],
                t: FloatArray) -> FloatArray:
    """The extra per-step values ``[sigma_k (ramps) | S_k, C_k (per sine pair)]``.

    Parameters
    ----------
    plan : InputPlan
    attacks : sequence of Attack
    positions : sequence of int
        As for :func:`input_plan`.
    t : ndarray
        The time grid (every breakpoint in it).

    Returns
    -------
    ndarray
        ``(t.size, plan.width)``; row ``k`` belongs to the step ``[t_k, t_{k+1}]``.
    """
    out = np.zeros((t.size, plan.width))
    ramp_at = {p: j for j, p in enumerate(plan.ramps)}
    sine_at = {pw: len(plan.ramps) + 2 * j for j, pw in enumerate(plan.sines)}
    for a, p in zip(attacks, positions, strict=True):
        if a.kind not in ("ramp", "sin"):
            continue
        s = t - a.start
        on = s >= -TIME_TOL          # as Attack.value: the step starting at the start
        if a.kind == "ramp":
            out[:, ramp_at[p]] += np.where(on, a.amplitude, 0.0)
        else:
            j = sine_at[(p, float(a.freq))]
            theta = a.freq * np.maximum(s, 0.0)
            out[:, j] += np.where(on, a.amplitude * np.sin(theta), 0.0)
            out[:, j + 1] += np.where(on, a.amplitude * np.cos(theta), 0.0)
    return out


def discretise_exact(topo: JointMatrices, h: float, cols: tuple[int, ...],
                     plan: InputPlan) -> tuple[FloatArray, FloatArray]:
    """``(Phi, [Gam0 | Gam1 ... | P - Gam0_c, Q ...])``: the exact step of length ``h``
    (see the module docstring); without ramps or sines exactly
    :func:`~retro_lmi.timedomain.simulate.joint.discretise`.

    Parameters
    ----------
    topo : JointMatrices
    h : float
        Step length (s).
    cols : tuple of int
        The run's input columns (of ``topo.G``).
    plan : InputPlan

    Returns
    -------
    Phi : ndarray
        ``exp(F h)``, ``(nz, nz)``.
    Gam : ndarray
        ``(nz, len(cols) + plan.width)``, to multiply ``[u_k | step_inputs row k]``.
    """
    if not plan.width:
        return discretise(topo, h, cols)
    G = topo.G[:, list(cols)]
    nz, nc, nr = topo.F.shape[0], G.shape[1], len(plan.ramps)
    size = nz + nc + plan.width
    aug = np.zeros((size, size))
    aug[:nz, :nz] = topo.F * h
    aug[:nz, nz:nz + nc] = G * h
    for r, p in enumerate(plan.ramps):
        aug[nz + p, nz + nc + r] = 1.0
    for j, (p, w) in enumerate(plan.sines):
        i = nz + nc + nr + 2 * j
        aug[:nz, i] = G[:, p] * h
        aug[i, i + 1] = w * h
        aug[i + 1, i] = -w * h
    E = augmented_expm(aug)
    Gam = E[:nz, nz:].copy()
    Gam[:, nc:nc + nr] *= h                      # Gam1 = h (Gam1 / h)
    for j, (p, _w) in enumerate(plan.sines):
        Gam[:, nc + nr + 2 * j] -= Gam[:, p]     # P - Gam0_c: u_k holds the sine sample
    return np.ascontiguousarray(E[:nz, :nz]), np.ascontiguousarray(Gam)

