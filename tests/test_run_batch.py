"""``Simulator.run_batch`` against one ``run`` per scenario (the second method): the
same trajectories to rounding, in order, whatever the grouping (scenarios with other
grids or ramp/sine plans, tiny memory budgets), with noise, events and a start."""

from __future__ import annotations

import numpy as np
import pytest

from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import radial_feeder
from retro_lmi.observers.designs import retrofit_design
from retro_lmi.timedomain.attacks import parse_attack
from retro_lmi.timedomain.simulate import Simulator, disconnect, reconnect

SCENARIOS = [
    ["s1:r[0]:step:1@1"],
    ["s2:r[0]:step:-2@1"],
    ["s3:y[0]:pulse:1,0.5@0.73"],            # another grid (breakpoints 0.73, 1.23)
    ["s4:r[0]:ramp:0.5@1"],                  # a ramp plan
    ["s2:r[0]:sin:1,3@0.5", "s1:x[0]:step:0.2@1"],
    [],                                      # no attack
    ["s4:r[0]:step:1@1"],
]


def _close(a: np.ndarray, b: np.ndarray) -> None:
    scale = max(1.0, float(np.max(np.abs(b), initial=0.0)))
    assert np.max(np.abs(a - b), initial=0.0) <= 1e-12 * scale


@pytest.mark.parametrize("design", ["retrofit", "conventional", "zero"])
@pytest.mark.parametrize("budget", [None, 1])
def test_batch_equals_single_runs(design: str, budget: int | None) -> None:
    net = radial_feeder(4)
    sim = Simulator(net, retrofit_design(net).gains, design=design, dt=0.01)
    kw = {"events": [disconnect(["s3"], 2.0), reconnect(["s3"], 3.5)],
          "noise": {"y": 0.01, "x": {"s2": 0.02}}, "seed": 7,
          "x0": {"s1": [0.3, -0.1]}, "e0": {"s4": [0.1, 0.0]}}
    scen = [[parse_attack(a) for a in s] for s in SCENARIOS]
    got = list(sim.run_batch(5.0, scen, batch_bytes=budget, **kw))
    assert len(got) == len(scen)
    for res, attacks in zip(got, scen, strict=True):
        ref = sim.run(5.0, attacks=attacks, **kw)
        assert res.t.shape == ref.t.shape and np.array_equal(res.t, ref.t)
        assert res.topology == ref.topology
        assert [a.label for a in res.attacks] == [a.label for a in ref.attacks]
        for key in ("x", "x_hat", "y", "y_hat", "residual", "w", "w_hat"):
            _close(getattr(res, key), getattr(ref, key))


def test_batch_refuses_the_closed_loop() -> None:
    sim = Simulator(radial_feeder(2), None, design="zero")
    with pytest.raises(InvalidOptionError, match="closed loop"):
        list(sim.run_batch(1.0, [[]], on_step=lambda t, e: []))
    assert list(sim.run_batch(1.0, [])) == []


@pytest.mark.parametrize("design", ["retrofit", "zero"])
def test_residual_only_batch_equals_single_runs(design: str) -> None:
    """signals="residual": the residual of every scenario as run() gives it (rows after
    a cut use the new topology's output map), nothing else stored."""
    net = radial_feeder(4)
    sim = Simulator(net, retrofit_design(net).gains, design=design, dt=0.01)
    kw = {"events": [disconnect(["s2"], 1.5), reconnect(["s2"], 3.0)],
          "noise": {"y": 0.01}, "seed": 3, "x0": {"s1": [0.3, -0.1]}}
    scen = [[parse_attack(a) for a in s] for s in SCENARIOS]
    for budget in (None, 1):
        got = list(sim.run_batch(5.0, scen, batch_bytes=budget, signals="residual", **kw))
        for res, attacks in zip(got, scen, strict=True):
            ref = sim.run(5.0, attacks=attacks, **kw)
            assert np.array_equal(res.t, ref.t) and res.topology == ref.topology
            _close(res.residual, ref.residual)
            assert res.x.shape == (ref.t.size, 0) and res.y.shape == (ref.t.size, 0)
    with pytest.raises(InvalidOptionError, match="signals"):
        list(sim.run_batch(1.0, [[]], signals="states"))  # type: ignore[arg-type]
