"""Time-domain simulation of a plant and its distributed observer under attacks and
disconnections.

Model
-----
The plant is eq. 1 with additive attacks (see :mod:`retro_lmi.timedomain.attacks`); the observer
is eq. 2 (``design`` ``zero``, ``conventional``, ``naive`` or ``eq2``: gains ``H_i``,
``zero`` forces ``H_i = 0``) or the retrofit observer eq. 6 (``design="retrofit"``),
realised by :func:`retro_lmi.observers.realize.observer`. The observer receives the
(possibly attacked, possibly noisy) measurements ``y`` and the *true* reference ``r``.
The residual is ``eps = y - y_hat``.

Topology and disconnection
--------------------------
The topology is the set of connected subsystems. Disconnecting ``Sigma_j`` cuts all
its couplings, both ways: ``w_j`` (and ``w_hat_j``) no longer reach the others, and
``v_j`` no longer receives theirs. The disconnected subsystem is **not** dropped: it
keeps running as an island (``x_j' = A_j x_j + B_j r_j + ...``), with its own local
observer, so that its residual stays available and reconnection (restoration) resumes
from its current state. States are continuous across events.

This is the **separation** of the detection unit (``after_cut="separate"``, the
default, and the simulator's behaviour since its first release): the observer is
built on the same topology as the plant, so at a cut the detection subunit ``O_j`` of
the disconnected subsystem is separated from the others, sends no ``w_hat_j`` and
receives none, and keeps monitoring the islanded ``Sigma_j`` from its own ``y_j`` and
``r_j``: its error dynamics are those of the island, ``A_j + H_j C_j`` (eq. 2) or
``spec A_j U spec(A_j + H_j C_j)`` (retrofit, eq. 6 on the one-subsystem network); the
remaining observers run on the remaining network (the connected subsystems without
``j``). The alternative
``after_cut="unchanged"`` models a detection unit that is *not* reconfigured: the
plant is cut, but every observer keeps the full network's couplings (``O_j`` still
sends ``w_hat_j`` to its old neighbours and receives theirs), so the observers'
model no longer matches the plant and the healthy subsystems' residuals move.
:func:`retro_lmi.timedomain.separation.separation_report` contrasts the two. What follows the
follow-up paper (Sasahara et al., IEEE TCST 2022, arXiv 2009.11205, of which only
the abstract was available to us): that the subunit of the disconnected subsystem is
separated and keeps monitoring it while the rest keep running. Our natural version:
the separated subunit is exactly the subsystem's own local observer with its design
gain (nothing is redesigned), its state is continuous across the cut, and the
normalisation ``gamma_i`` of the tests is not recomputed after a cut.

Discretisation
--------------
Between events the joint plant + observer system is LTI; each step is its exact
solution, from one matrix exponential of an augmented (Van Loan) matrix, with the
matrices cached per topology and step length, so that long runs cost one
matrix-vector product per step. The time grid is uniform (``dt``) with every event
time and every attack breakpoint inserted, so inside a step every deterministic input
is constant, linear or a sine: references, steps, pulses and ``array`` samples
(piecewise constant by definition) are exact with the zero-order hold
(``[[F, G], [0, 0]] h``); ramps are exact with a first-order hold (the slope term
``int_0^h exp(F (h - s)) s ds G``); sines are exact through a rotation block in the
augmented matrix (see :mod:`retro_lmi.timedomain.simulate.exact` for the derivation). Only the
noise is held over each step (it is defined that way). Outputs are sampled at the grid
points.

Noise
-----
``noise={"y": spec_y, "x": spec_x}``: measurement noise on ``y`` and process noise on
``x'``, Gaussian samples per step, held over the step, from
``numpy.random.default_rng(seed)``. ``spec`` is a standard deviation (every channel) or
a mapping ``{id: entry}``, each entry a standard deviation, a vector of per-channel
standard deviations, or a covariance matrix (``l_i x l_i`` for ``y``, ``n_i x n_i`` for
``x``; symmetric positive semidefinite, singular allowed). Uncorrelated channels are
drawn exactly as before covariances existed (the same samples for the same seed);
correlated ones through the symmetric square root of the covariance. Continuous-time
intensities (the ``retro-lmi/noise@1`` file of the Kalman-Bucy design) become the
per-sample covariances ``W / dt``, ``V / dt`` with
:func:`~retro_lmi.timedomain.simulate.noise.noise_from_intensities`. Forms, drawing order and
the derivation: :mod:`retro_lmi.timedomain.simulate.noise`.
"""

from __future__ import annotations

# the constants and _merge_times (imported "as" themselves) are names of the former
# single module that stay importable from here
from .events import Event, disconnect, reconnect, set_reference
from .initial import (
    InitialValue,
    armed,
    check_arm_after,
    initial_vector,
    observer_start,
    start_settings,
)
from .joint import DROP_TOL as DROP_TOL
from .joint import SPARSE_DENSITY as SPARSE_DENSITY
from .results import SimulationResult, column_names, subsystem_slices
from .simulator import AFTER_CUT, AfterCut, Simulator, simulate
from .simulator import _merge_times as _merge_times
from .size import DESIGN_NAMES, DesignName, TrajectorySize, trajectory_size
from .size import MIN_DT as MIN_DT
from .size import OBSERVER_KIND as OBSERVER_KIND
from .size import ROW_BLOCK as ROW_BLOCK

__all__ = [
    "AFTER_CUT",
    "DESIGN_NAMES",
    "BATCH_BYTES",
    "MAX_TRAJECTORY_BYTES",
    "DesignName",
    "AfterCut",
    "Event",
    "InitialValue",
    "SimulationResult",
    "Simulator",
    "TrajectorySize",
    "armed",
    "check_arm_after",
    "column_names",
    "disconnect",
    "initial_vector",
    "observer_start",
    "reconnect",
    "set_reference",
    "simulate",
    "start_settings",
    "subsystem_slices",
    "trajectory_size",
]

#: A run refuses to start when its stored trajectories (and the per-step arrays held
#: with them) would need more memory than this (bytes; see :func:`trajectory_size`).
#: :meth:`Simulator.run` reads it here at each run, so it can be changed.
MAX_TRAJECTORY_BYTES = 2 * 1024**3

#: Memory for the states of the scenarios :meth:`Simulator.run_batch` steps at once
#: (bytes); read at each call.
BATCH_BYTES = 256 * 1024**2
