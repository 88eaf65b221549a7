"""Tests for :mod:`retro_lmi.timedomain.attacks`: waveforms against closed forms, the command-line
syntax, and the validation of attacks against a network."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.system import Network, Subsystem
from retro_lmi.timedomain.attacks import (
    CHANNELS,
    KINDS,
    Attack,
    attack_columns,
    parse_attack,
    validate_attacks,
)

T = np.linspace(0.0, 6.0, 601)  # step 0.01, includes the breakpoints used below


def _net() -> Network:
    """s1: n=2, q=1, l=1, m=1; s2: n=1, q=2, l=3, m=2; s3: n=1, q=1, l=1, m=0."""
    s1 = Subsystem("s1", -np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((1, 2)),
                   B=np.ones((2, 1)))
    s2 = Subsystem("s2", [[-1.0]], np.ones((1, 1)), np.ones((2, 1)), np.ones((3, 1)),
                   B=np.ones((1, 2)))
    s3 = Subsystem("s3", [[-2.0]], [[1.0]], [[1.0]], [[1.0]])
    return Network([s1, s2, s3], {("s1", "s3"): [[0.5]], ("s3", "s1"): [[0.5]]})


# ------------------------------------------------------------------ waveforms
def test_step_closed_form() -> None:
    a = Attack("s1", "y", 0, "step", 2.5, start=1.5)
    want = np.array([2.5 if t >= 1.5 else 0.0 for t in T])
    assert_allclose(a.value(T), want, rtol=0, atol=0)
    assert a.breakpoints() == [1.5]


def test_ramp_closed_form() -> None:
    a = Attack("s1", "x", 1, "ramp", -0.7, start=2.0)
    want = np.where(T >= 2.0, -0.7 * (T - 2.0), 0.0)
    assert_allclose(a.value(T), want, rtol=1e-14, atol=1e-14)
    assert a.breakpoints() == [2.0]


def test_sin_closed_form() -> None:
    a = Attack("s1", "w", 0, "sin", 1.3, start=0.5, freq=6.0)
    want = np.array([1.3 * math.sin(6.0 * (t - 0.5)) if t >= 0.5 else 0.0 for t in T])
    assert_allclose(a.value(T), want, rtol=1e-13, atol=1e-13)


def test_pulse_closed_form_is_right_open() -> None:
    a = Attack("s1", "r", 0, "pulse", 4.0, start=1.0, duration=0.5)
    want = np.array([4.0 if 1.0 <= t < 1.5 else 0.0 for t in T])
    assert_allclose(a.value(T), want, rtol=0, atol=0)
    assert a.value([1.0, 1.499999, 1.5]).tolist() == [4.0, 4.0, 0.0]
    assert a.breakpoints() == [1.0, 1.5]


@pytest.mark.parametrize("hold", [False, True])
def test_array_samples_and_hold_last(hold: bool) -> None:
    times, values = (0.0, 0.4, 1.0), (1.0, -2.0, 3.0)
    a = Attack("s2", "y", 2, "array", start=2.0, times=times, values=values, hold_last=hold)

    tol = 1e-9  # times within 1e-9 of a sample time belong to that sample

    def ref(t: float) -> float:
        s = t - 2.0
        if s < -tol:
            return 0.0
        if s < 0.4 - tol:
            return 1.0
        if s < 1.0 - tol:
            return -2.0
        return 3.0 if hold else 0.0

    assert_allclose(a.value(T), [ref(t) for t in T], rtol=0, atol=0)
    assert_allclose(a.breakpoints(), [2.0, 2.4, 3.0], rtol=0, atol=1e-15)


def test_value_is_zero_before_start_for_every_kind() -> None:
    t = np.array([0.0, 0.3, 0.999])
    for kind in ("step", "ramp", "sin", "pulse"):
        assert np.all(Attack("s1", "y", 0, kind, 5.0, start=1.0).value(t) == 0.0)
    arr = Attack("s1", "y", 0, "array", start=1.0, times=(0.0,), values=(7.0,),
                 hold_last=True)
    assert np.all(arr.value(t) == 0.0)
    assert arr.value([1.0, 100.0]).tolist() == [7.0, 7.0]


# ----------------------------------------------------------- attack validation
@pytest.mark.parametrize(("kwargs", "match"), [
    ({"channel": "v"}, r"channel 'v', must be one of x, w, y, r"),
    ({"kind": "square"}, r"kind 'square', must be one of"),
    ({"index": -1}, r"index -1 must be an integer >= 0"),
    ({"index": 1.5}, r"index 1.5 must be an integer >= 0"),
    ({"amplitude": math.nan}, r"^attack s1:y\[0\]:step:nan@0: amplitude = nan is not finite"),
    ({"amplitude": math.inf}, r"^attack s1:y\[0\]:step:inf@0: amplitude = inf is not finite"),
    ({"start": math.nan}, r"^attack s1:y\[0\]:step:1@nan: start = nan is not finite"),
    ({"start": -0.5}, r"start time -0.5 < 0"),
    ({"freq": math.inf}, r"freq = inf is not finite"),
    ({"kind": "pulse", "duration": 0.0}, r"pulse duration must be > 0"),
    ({"kind": "pulse", "duration": -1.0}, r"pulse duration must be > 0"),
    ({"amplitude": "1"}, r"^attack on 's1': amplitude = '1' is not a number"),
    ({"amplitude": True}, r"amplitude = True is not a number"),
])
def test_attack_rejects_bad_parameters(kwargs: dict, match: str) -> None:
    base = {"subsystem": "s1", "channel": "y", "index": 0, "kind": "step"}
    with pytest.raises(InvalidOptionError, match=match):
        Attack(**{**base, **kwargs})


@pytest.mark.parametrize(("times", "values", "match"), [
    ((), (), r"equally long 1-D times and values"),
    ((0.0, 1.0), (1.0,), r"equally long 1-D times and values"),
    ((0.0, 1.0), (1.0, math.nan), r"array:2 samples@0: values\[1\] = nan is not finite"),
    ((0.0, math.nan), (1.0, 2.0), r"array:2 samples@0: times\[1\] = nan is not finite"),
    ((0.0, math.inf), (1.0, 2.0), r"times\[1\] = inf is not finite"),
    ((0.0, 1.0), (1.0, -1e300), r"values\[1\] = -1e\+300 is too large"),
    ((0.0, 1e300), (1.0, 2.0), r"times\[1\] = 1e\+300 is too large"),
    ((0.1, 1.0), (1.0, 2.0), r"must start at 0"),
    ((0.0, 1.0, 1.0), (1.0, 2.0, 3.0), r"increase strictly"),
    ((0.0, 2.0, 1.0), (1.0, 2.0, 3.0), r"increase strictly"),
])
def test_array_attack_rejects_bad_samples(times: tuple, values: tuple, match: str) -> None:
    with pytest.raises(InvalidOptionError, match=match):
        Attack("s1", "y", 0, "array", times=times, values=values)


def test_array_attack_converts_to_floats() -> None:
    a = Attack("s1", "y", 0, "array", times=[0, 1], values=np.array([1, 2]))
    assert a.times == (0.0, 1.0) and a.values == (1.0, 2.0)
    assert all(isinstance(x, float) for x in a.times + a.values)


# --------------------------------------------------------- command-line syntax
@pytest.mark.parametrize(("text", "want"), [
    ("s4:r[0]:step:1.0@1.0", Attack("s4", "r", 0, "step", 1.0, start=1.0)),
    ("s2:y[0]:ramp:0.5@2", Attack("s2", "y", 0, "ramp", 0.5, start=2.0)),
    ("s1:x[1]:sin:1.0,6.28@1", Attack("s1", "x", 1, "sin", 1.0, start=1.0, freq=6.28)),
    ("s3:w[0]:pulse:2.0,0.5@1", Attack("s3", "w", 0, "pulse", 2.0, start=1.0,
                                        duration=0.5)),
    ("  bus-7:y[12]:step:-3e-2@0  ", Attack("bus-7", "y", 12, "step", -0.03, start=0.0)),
])
def test_parse_attack(text: str, want: Attack) -> None:
    got = parse_attack(text)
    assert got == want
    assert isinstance(got.index, int)


@pytest.mark.parametrize("a", [
    Attack("s4", "r", 0, "step", 1.0, start=1.0),
    Attack("s2", "y", 3, "ramp", -0.25, start=2.5),
    Attack("s1", "x", 1, "sin", 1.5, start=0.0, freq=6.28),
    Attack("s3", "w", 0, "pulse", 2.0, start=1.0, duration=0.5),
])
def test_label_round_trips_through_parse(a: Attack) -> None:
    assert parse_attack(a.label) == a


def test_array_label() -> None:
    a = Attack("s1", "y", 0, "array", start=1.0, times=(0.0, 1.0, 2.0), values=(1, 2, 3))
    assert a.label == "s1:y[0]:array:3 samples@1"


@pytest.mark.parametrize(("text", "match"), [
    ("s4:r[0]:step:1.0", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    ("s4:r0:step:1.0@1", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    ("s4:r[-1]:step:1.0@1", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    (":r[0]:step:1.0@1", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    ("s4:r[0]:step:1.0@", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    ("s4:r[0]:step:1.0@1@2", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    ("", r"expected ID:CHANNEL\[INDEX\]:KIND:PARAMS@START"),
    ("s4:r[0]:step:one@1", r"parameters and start time must be numbers"),
    ("s4:r[0]:step:1@soon", r"parameters and start time must be numbers"),
    ("s4:r[0]:step:@1", r"step takes 1 parameter\(s\), got 0"),
    ("s4:r[0]:step:1,2@1", r"step takes 1 parameter\(s\), got 2"),
    ("s4:r[0]:sin:1@1", r"sin takes 2 parameter\(s\), got 1"),
    ("s4:r[0]:pulse:1@1", r"pulse takes 2 parameter\(s\), got 1"),
    ("s4:r[0]:square:1@1", r"kind 'square', must be one of step, ramp, sin, pulse"),
    ("s4:r[0]:array:1@1", r"array attacks are given in Python or JSON"),
    ("s4:q[0]:step:1@1", r"channel 'q', must be one of x, w, y, r"),
    ("s4:r[0]:step:1@-1", r"start time -1.0 < 0"),
    ("s4:r[0]:step:nan@1", r"^attack s4:r\[0\]:step:nan@1: amplitude = nan is not finite"),
    ("s4:r[0]:step:1@inf", r"^attack s4:r\[0\]:step:1@inf: start = inf is not finite"),
    ("s4:r[0]:pulse:1,0@1", r"pulse duration must be > 0"),
])
def test_parse_attack_rejects(text: str, match: str) -> None:
    with pytest.raises(InvalidOptionError, match=match):
        parse_attack(text)


# ------------------------------------------------------------- sizes of the numbers
_TOO_LARGE = r"is too large \(\|x\| > 1\.3e\+154: its square overflows float64\)$"
_NOT_FINITE = r"is not finite \(as a float\)$"


@pytest.mark.parametrize(("text", "match"), [
    ("s1:r[0]:step:1e300@1", r"^attack s1:r\[0\]:step:1e\+300@1: amplitude = 1e\+300 "
     + _TOO_LARGE),
    ("s1:r[0]:step:-2e154@1", r"^attack s1:r\[0\]:step:-2e\+154@1: amplitude = -2e\+154 "
     + _TOO_LARGE),
    ("s1:r[0]:step:nan@1", r"^attack s1:r\[0\]:step:nan@1: amplitude = nan " + _NOT_FINITE),
    ("s1:r[0]:step:-inf@1", r"^attack s1:r\[0\]:step:-inf@1: amplitude = -inf " + _NOT_FINITE),
    ("s1:r[0]:step:1e400@1", r"^attack s1:r\[0\]:step:inf@1: amplitude = inf " + _NOT_FINITE),
    ("s1:r[0]:ramp:1e300@1", r"^attack s1:r\[0\]:ramp:1e\+300@1: amplitude \(the ramp's "
     r"slope per second\) = 1e\+300 " + _TOO_LARGE),
    ("s1:r[0]:ramp:nan@1", r"^attack s1:r\[0\]:ramp:nan@1: amplitude \(the ramp's slope per "
     r"second\) = nan " + _NOT_FINITE),
    ("s1:r[0]:sin:1e300,1@1", r"^attack s1:r\[0\]:sin:1e\+300,1@1: amplitude = 1e\+300 "
     + _TOO_LARGE),
    ("s1:r[0]:sin:1,1e300@1", r"^attack s1:r\[0\]:sin:1,1e\+300@1: freq \(rad/s\) = 1e\+300 "
     + _TOO_LARGE),
    ("s1:r[0]:sin:1,inf@1", r"^attack s1:r\[0\]:sin:1,inf@1: freq \(rad/s\) = inf "
     + _NOT_FINITE),
    ("s1:r[0]:pulse:1e300,1@1", r"^attack s1:r\[0\]:pulse:1e\+300,1@1: amplitude = 1e\+300 "
     + _TOO_LARGE),
    ("s1:r[0]:pulse:1,1e300@1", r"^attack s1:r\[0\]:pulse:1,1e\+300@1: duration = 1e\+300 "
     + _TOO_LARGE),
    ("s1:r[0]:pulse:1,nan@1", r"^attack s1:r\[0\]:pulse:1,nan@1: duration = nan "
     + _NOT_FINITE),
    ("s1:r[0]:step:1@1e300", r"^attack s1:r\[0\]:step:1@1e\+300: start = 1e\+300 "
     + _TOO_LARGE),
])
def test_attack_numbers_must_be_finite_and_sane(text: str, match: str) -> None:
    """One line naming the attack (its label) and the parameter, for the command-line
    form and for the dataclass alike."""
    with pytest.raises(InvalidOptionError, match=match) as err:
        parse_attack(text)
    assert "\n" not in str(err.value)


def test_attack_magnitude_limit_is_numerics_limit() -> None:
    """Just below :data:`MAX_INPUT_MAGNITUDE` is accepted, just above refused."""
    from retro_lmi.numerics import MAX_INPUT_MAGNITUDE

    ok = Attack("s1", "y", 0, "sin", MAX_INPUT_MAGNITUDE, freq=-MAX_INPUT_MAGNITUDE)
    assert ok.amplitude == MAX_INPUT_MAGNITUDE
    big = math.nextafter(MAX_INPUT_MAGNITUDE, math.inf)
    for field in ("amplitude", "freq", "duration", "start"):
        with pytest.raises(InvalidOptionError, match=rf"{field}.* = .* is too large"):
            Attack("s1", "y", 0, "pulse" if field == "duration" else "sin", **{field: big})


def test_ramp_value_by_the_horizon_is_checked() -> None:
    """A ramp slope below the limit whose value by ``t_end`` is above it is refused by
    validate_attacks (it knows the horizon); the slope alone is fine without one."""
    a = parse_attack("s1:y[0]:ramp:1e154@1")
    assert validate_attacks(_net(), [a]) == [a]
    assert validate_attacks(_net(), [a], t_end=1.1) == [a]
    with pytest.raises(InvalidOptionError, match=r"^attack s1:y\[0\]:ramp:1e\+154@1: amplitude "
                       r"\(the ramp's slope per second\) = 1e\+154 reaches 9e\+154 by "
                       r"t_end = 10, which is too large"):
        validate_attacks(_net(), [a], t_end=10.0)


# ---------------------------------------------------- validation against a network
def test_validate_attacks_accepts_every_channel_component() -> None:
    net = _net()
    sizes = {"s1": {"x": 2, "w": 1, "y": 1, "r": 1}, "s2": {"x": 1, "w": 2, "y": 3, "r": 2},
             "s3": {"x": 1, "w": 1, "y": 1, "r": 0}}
    atts = [Attack(sid, ch, k, "step", start=0.0) for sid, d in sizes.items()
            for ch, size in d.items() for k in range(size)]
    assert validate_attacks(net, iter(atts), t_end=1.0) == atts
    assert set(CHANNELS) == {"x", "w", "y", "r"}
    assert "array" in KINDS


@pytest.mark.parametrize(("sid", "channel", "index", "size"), [
    ("s1", "x", 2, 2), ("s1", "w", 1, 1), ("s1", "y", 1, 1), ("s1", "r", 1, 1),
    ("s2", "x", 1, 1), ("s2", "w", 2, 2), ("s2", "y", 3, 3), ("s2", "r", 2, 2),
    ("s3", "r", 0, 0),
])
def test_validate_attacks_rejects_index_out_of_range(sid: str, channel: str, index: int,
                                                     size: int) -> None:
    a = Attack(sid, channel, index, "step")
    with pytest.raises(InvalidOptionError, match=rf"channel {channel} of '{sid}' has {size} "
                       rf"component\(s\), index {index} is out of range"):
        validate_attacks(_net(), [a])


def test_validate_attacks_rejects_unknown_id() -> None:
    with pytest.raises(InvalidOptionError,
                       match=r"unknown subsystem id 's9'; known ids: s1, s2, s3"):
        validate_attacks(_net(), [Attack("s9", "y", 0, "step")])


@pytest.mark.parametrize("start", [5.0, 5.5, 100.0])
def test_validate_attacks_rejects_start_outside_horizon(start: float) -> None:
    a = Attack("s1", "y", 0, "step", start=start)
    with pytest.raises(InvalidOptionError, match=r"outside the horizon \[0, 5\)"):
        validate_attacks(_net(), [a], t_end=5.0)
    assert validate_attacks(_net(), [a]) == [a]  # no horizon given: no check


def test_validate_attacks_start_just_inside_horizon() -> None:
    a = Attack("s1", "y", 0, "step", start=4.999)
    assert validate_attacks(_net(), [a], t_end=5.0) == [a]


def test_validate_attacks_rejects_non_attacks() -> None:
    with pytest.raises(TypeError, match=r"attacks must be Attack objects, got str"):
        validate_attacks(_net(), ["s1:y[0]:step:1@0"])


def test_attack_columns_stacked_offsets() -> None:
    # stacked offsets by hand: n = [2, 1, 1] -> s2 starts at 2, s3 at 3; q = [1, 2, 1];
    # l = [1, 3, 1] -> s2's y[2] is column 1 + 2 = 3; m = [1, 2, 0]
    atts = [Attack("s2", "y", 2, "step"), Attack("s3", "x", 0, "step"),
            Attack("s2", "w", 1, "step"), Attack("s2", "r", 1, "step"),
            Attack("s1", "y", 0, "step")]
    assert attack_columns(_net(), atts) == {"x": [3], "w": [2], "y": [3, 0], "r": [2]}
