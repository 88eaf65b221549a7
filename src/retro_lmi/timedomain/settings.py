"""Every choice of a time-domain run in one validated object: :class:`RunSettings`.

:func:`~retro_lmi.timedomain.compare.compare_designs`,
:func:`~retro_lmi.timedomain.isolation.isolate` and
:func:`~retro_lmi.timedomain.separation.separation_report` take one (``settings=``);
their keyword arguments are a convenience that builds it. The command line builds it
from its flags. :meth:`RunSettings.validate` holds every rule on the values and on their
combinations, once; its errors are :class:`SettingError`, whose message names the
parameters (``far``, ``auto_disconnect``) and which the command line re-words with its
flags (``--far``, ``--auto-disconnect``) from the one table of parameter names it keeps.

A field left at ``None`` is *not given*: :meth:`RunSettings.validate` refuses a field
that does not apply with the others (``runs`` without ``far``, ``seed`` without noise,
``restore_after`` without ``auto_disconnect``, ...) rather than ignoring it, and the
properties :attr:`~RunSettings.n_runs`, :attr:`~RunSettings.noise_seed`,
:attr:`~RunSettings.test_threshold`, :attr:`~RunSettings.cut_mode` and
:attr:`~RunSettings.calibration_length` give the value a run uses.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from ..exceptions import InvalidOptionError
from ..options import as_list, check_scalar, one_of
from ..system import Network
from .attacks import ATTACK_START_S, Attack, parse_attack, validate_attacks
from .detect.calibration import MIN_EXPECTED_ALARMS, default_calibration_seconds
from .detect.detectors import TESTS, TestKind
from .detect.gain import GAMMA_MODES, GammaMode
from .simulate.events import Event
from .simulate.initial import InitialValue, initial_vector, start_settings
from .simulate.noise import is_noisy, parse_noise
from .simulate.simulator import AFTER_CUT, AfterCut
from .simulate.size import MIN_DT

__all__ = ["DEFAULT_RUNS", "DEFAULT_SEED", "DEFAULT_THRESHOLD", "TASKS", "RunSettings",
           "SettingError", "Task", "attack_scenarios", "default_attacks"]

#: Monte Carlo runs of ``far`` when ``runs`` is not given.
DEFAULT_RUNS = 10
#: Seed of the noise when ``seed`` is not given.
DEFAULT_SEED = 0
#: Threshold of the normalised test when ``threshold`` is not given.
DEFAULT_THRESHOLD = 0.95

#: What a run is for; :meth:`RunSettings.validate` adds the rules of each.
Task = Literal["compare", "isolate", "separation"]
TASKS: tuple[Task, ...] = ("compare", "isolate", "separation")


class SettingError(InvalidOptionError):
    """An :class:`~retro_lmi.exceptions.InvalidOptionError` about :class:`RunSettings`
    fields, worded with their parameter names (``str(err)``) or with other names for
    them (:meth:`named`, how the command line says its flags).

    Parameters
    ----------
    template : str
        The message, with ``{0}``, ``{1}``, ... where the parameters are named.
    parameters : sequence of str
        The parameter names, in the template's order.
    """

    def __init__(self, template: str, *parameters: str) -> None:
        self.template = template
        self.parameters = tuple(parameters)
        super().__init__(self.named({}))

    def named(self, names: Mapping[str, str]) -> str:
        """The message with each parameter called ``names[parameter]`` (its own name
        when ``names`` has none).

        Examples
        --------
        >>> err = SettingError("{0} applies to {1}", "runs", "far")
        >>> str(err), err.named({"runs": "--runs", "far": "--far"})
        ('runs applies to far', '--runs applies to --far')
        """
        return self.template.format(*(names.get(p, p) for p in self.parameters))


def _literal(text: str) -> str:
    """``text`` safe inside a :class:`SettingError` template."""
    return text.replace("{", "{{").replace("}", "}}")


def _number(value: object, name: str, *, minimum: float | None = None,
            strict: bool = True, integer: bool = False, unit: str | None = None) -> float:
    """:func:`~retro_lmi.options.check_scalar`, its error a :class:`SettingError`
    ``NAME VALUE: must be RULE``."""
    try:
        return check_scalar(value, name, minimum=minimum, strict=strict, integer=integer,
                            unit=unit)
    except InvalidOptionError as exc:
        rule = str(exc).partition(", must be ")[2]
        raise SettingError("{0} " + _literal(f"{value!r}: must be {rule}"), name) from None


def _choice(value: object, name: str, allowed: tuple[str, ...]) -> Any:
    """:func:`~retro_lmi.options.one_of`, its error as a :class:`SettingError`."""
    try:
        return one_of(name, value, allowed)
    except InvalidOptionError as exc:
        raise SettingError("{0}" + _literal(str(exc)[len(name):]), name) from None


def default_attacks(network: Network, start: float = ATTACK_START_S) -> list[Attack]:
    """A unit step at ``start`` on each subsystem's first reference (its first
    measurement when it has no reference; none when it has neither), as the report
    uses.

    Parameters
    ----------
    network : Network
    start : float
        Start of every attack (s).

    Returns
    -------
    list of Attack

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> [a.label for a in default_attacks(radial_feeder(2))]
    ['s1:r[0]:step:1@1', 's2:r[0]:step:1@1']
    """
    out = []
    for s in network.subsystems:
        if s.m > 0:
            out.append(Attack(s.id, "r", 0, "step", 1.0, start=start))
        elif s.l > 0:
            out.append(Attack(s.id, "y", 0, "step", 1.0, start=start))
    return out


def attack_scenarios(network: Network, attacks: Attack | str | Iterable[Any] | None,
                     t_end: float) -> list[tuple[Attack, ...]]:
    """The attack scenarios of a run, each validated against the network and the
    horizon.

    Parameters
    ----------
    network : Network
    attacks : Attack, str, iterable or None
        Each scenario an :class:`~retro_lmi.timedomain.attacks.Attack`, its string
        ``ID:CHANNEL[INDEX]:KIND:PARAMS@START`` or a sequence of them (simultaneous
        attacks, the first measured; an empty one is a run without attack); one Attack
        or one string is one scenario. None: :func:`default_attacks`, one scenario per
        subsystem.
    t_end : float
        The horizon (s).

    Returns
    -------
    list of tuple of Attack

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> [[a.label for a in s] for s in attack_scenarios(radial_feeder(2),
    ...                                                  "s2:r[0]:step:2@1", 5.0)]
    [['s2:r[0]:step:2@1']]
    """
    if attacks is None:
        return [(a,) for a in validate_attacks(network, default_attacks(network), t_end)]
    out = []
    for item in as_list(attacks, "attacks", single=(str, Attack)):
        group = as_list(item, "attacks", single=(str, Attack))
        parsed = [parse_attack(a) if isinstance(a, str) else a for a in group]
        out.append(tuple(validate_attacks(network, parsed, t_end)))
    return out


@dataclass(frozen=True, eq=False)
class RunSettings:
    """The settings of a time-domain run (see the module notes; ``None`` is not given).

    Parameters
    ----------
    t_end, dt : float
        Horizon and step (s); ``0 < dt <= t_end``. Default step 0.01 s; a
        discrete-time network steps at its sampling period (another ``dt`` is refused).
    noise : mapping, optional
        ``{"y": spec, "x": spec}`` (:func:`~retro_lmi.timedomain.simulate.noise.parse_noise`).
    seed : int, optional
        Seed of the noise (every run and the Monte Carlo); needs noise. Default 0.
    threshold : float, optional
        Threshold of the normalised test (> 0); needs an attack. Default 0.95.
    far : float, optional
        False alarms per hour: also measure each test's delay at a threshold
        calibrated for it (needs noise and an attack in every scenario; open loop, so
        not with ``events`` or ``auto_disconnect``).
    runs : int, optional
        Monte Carlo runs of ``far`` (>= 1; default 10).
    calibration_seconds : float, optional
        Seconds of stationary noise for each calibration and again for its out-of-sample
        check (with ``far``; default
        :func:`~retro_lmi.timedomain.detect.default_calibration_seconds`).
    test : {"normalized", "chi2", "cusum"}, optional
        The test whose first alarms :func:`~retro_lmi.timedomain.isolation.isolate`
        reports with ``far`` (default normalized).
    events : sequence of Event
        Disconnections and reconnections of every run with attacks.
    auto_disconnect : bool
        Disconnect a subsystem when its local test fires (needs an attack in every
        scenario).
    restore_after : float, optional
        With ``auto_disconnect``: reconnect this many seconds after the alarm (> 0).
    x0, e0 : array_like or mapping, optional
        Initial plant state and estimation error (stacked, or ``{id: vector}``).
    arm_after : float
        Alarms before this time (s, ``0 <= arm_after < t_end``) are not counted.
    gamma : {"network", "local"}
        The normalisation of each local test.
    after_cut : {"separate", "unchanged"}, optional
        The detection unit after a cut (default separate).
    roc : bool
        With ``far``: also the ROC curve of each test.
    roc_horizon : float, optional
        With ``roc``: the detection window after the attack start (s, > 0).

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> s = RunSettings(t_end=5.0, noise={"y": 0.01}, far=1.0).validate(radial_feeder(2))
    >>> s.n_runs, s.noise_seed, s.calibration_length
    (10, 0, 72000.0)
    >>> try:
    ...     RunSettings(runs=5).validate(radial_feeder(2))
    ... except SettingError as err:
    ...     print(err.named({"runs": "--runs", "far": "--far"}))
    --runs applies to the Monte Carlo of --far; give --far or drop --runs
    """

    t_end: float = 10.0
    dt: float | None = None
    noise: Mapping[str, Any] | None = None
    seed: int | None = None
    threshold: float | None = None
    far: float | None = None
    runs: int | None = None
    calibration_seconds: float | None = None
    test: TestKind | None = None
    events: Sequence[Event] = ()
    auto_disconnect: bool = False
    restore_after: float | None = None
    x0: InitialValue = None
    e0: InitialValue = None
    arm_after: float = 0.0
    gamma: GammaMode = "network"
    after_cut: AfterCut | None = None
    roc: bool = False
    roc_horizon: float | None = None
    #: set by :meth:`validate`: the network the settings were checked against
    checked_for: str | None = field(default=None, repr=False, compare=False)

    @classmethod
    def build(cls, settings: RunSettings | None = None, **options: Any) -> RunSettings:
        """``settings`` with ``options`` replacing its fields (a new object), or new
        settings from ``options``; an unknown option is a ``TypeError`` naming it.

        Parameters
        ----------
        settings : RunSettings, optional
        **options
            Fields of :class:`RunSettings`.

        Returns
        -------
        RunSettings
        """
        names = {f.name for f in dataclasses.fields(cls)} - {"checked_for"}
        unknown = sorted(set(options) - names)
        if unknown:
            raise TypeError(f"unknown run setting(s) {', '.join(unknown)}; the settings "
                            f"are {', '.join(sorted(names))}")
        if settings is None:
            return cls(**options)
        if not isinstance(settings, RunSettings):
            raise TypeError(f"settings: give a RunSettings; got {type(settings).__name__}")
        return dataclasses.replace(settings, checked_for=None, **options)

    # -- the values a run uses -------------------------------------------------------
    @property
    def step(self) -> float:
        """The step (s): ``dt``, default 0.01 (validated settings of a discrete network
        carry its sampling period)."""
        return 0.01 if self.dt is None else float(self.dt)

    @property
    def n_runs(self) -> int:
        """Monte Carlo runs (``runs``, default :data:`DEFAULT_RUNS`)."""
        return DEFAULT_RUNS if self.runs is None else int(self.runs)

    @property
    def noise_seed(self) -> int:
        """Seed of the noise (``seed``, default :data:`DEFAULT_SEED`)."""
        return DEFAULT_SEED if self.seed is None else int(self.seed)

    @property
    def test_threshold(self) -> float:
        """Threshold of the normalised test (default :data:`DEFAULT_THRESHOLD`)."""
        return DEFAULT_THRESHOLD if self.threshold is None else float(self.threshold)

    @property
    def cut_mode(self) -> AfterCut:
        """The detection unit after a cut (``after_cut``, default ``separate``)."""
        return "separate" if self.after_cut is None else self.after_cut

    @property
    def far_test(self) -> TestKind:
        """The test :func:`~retro_lmi.timedomain.isolation.isolate` reports with ``far``."""
        return "normalized" if self.test is None else self.test

    @property
    def noise_map(self) -> dict[str, Any]:
        """``noise`` as a dict (empty when not given)."""
        return dict(self.noise or {})

    @property
    def calibration_length(self) -> float:
        """Seconds of noise of each calibration (0 without ``far``)."""
        if self.far is None:
            return 0.0
        if self.calibration_seconds is not None:
            return float(self.calibration_seconds)
        return default_calibration_seconds(self.far)

    def calibration_note(self) -> str | None:
        """A note when the calibration holds fewer than
        :data:`~retro_lmi.timedomain.detect.calibration.MIN_EXPECTED_ALARMS` expected
        false alarms (None otherwise)."""
        if self.far is None:
            return None
        cal_s = self.calibration_length
        expected = cal_s * self.far / 3600.0
        if expected >= MIN_EXPECTED_ALARMS:
            return None
        return (f"the thresholds for {self.far:g} false alarms/h are calibrated on "
                f"{cal_s:g} s of noise, {expected:.3g} expected false alarms (fewer than "
                f"{MIN_EXPECTED_ALARMS:g}): the thresholds are coarse (the out-of-sample "
                "rates and their intervals say how far off); raise calibration_seconds")

    def start(self, network: Network) -> dict[str, Any]:
        """The run's start as JSON-safe settings (``x0``, ``e0`` per id, ``arm_after``,
        ``gamma``)."""
        return {**start_settings(network, self.x0, self.e0, self.arm_after),
                "gamma": self.gamma}

    def to_dict(self, network: Network) -> dict[str, Any]:
        """The settings as JSON-safe values, defaults resolved (events as labels)."""
        return {"t_end": float(self.t_end), "dt": self.step,
                "noise": self.noise_map, "seed": self.noise_seed,
                "threshold": self.test_threshold, "far": self.far,
                "runs": self.n_runs,
                "calibration_seconds": self.calibration_length if self.far else None,
                "test": self.far_test if self.far is not None else "normalized",
                "events": [repr(e) for e in self.events],
                "auto_disconnect": bool(self.auto_disconnect),
                "restore_after": self.restore_after, **self.start(network),
                "after_cut": self.cut_mode, "roc": bool(self.roc),
                "roc_horizon": self.roc_horizon}

    # -- the rules --------------------------------------------------------------------
    def validate(self, network: Network,
                 scenarios: Sequence[Sequence[Attack]] | None = None, *,
                 task: Task = "compare") -> RunSettings:
        """Check every value and every combination; the settings as a run uses them.

        Parameters
        ----------
        network : Network
            The network of the run (``x0``, ``e0``, ``noise`` are checked against it).
        scenarios : sequence of sequence of Attack, optional
            The run's attack scenarios (:func:`attack_scenarios`), for the rules that
            need attacks; None skips those rules.
        task : {"compare", "isolate", "separation"}
            The rules of the function the settings are for.

        Returns
        -------
        RunSettings
            A copy with the numbers as floats, ``x0``/``e0`` as stacked vectors,
            ``noise`` as a dict and ``events`` as a tuple; validating it again gives
            the same.

        Raises
        ------
        SettingError
            The first rule broken; the message names the parameters.
        """
        task = _choice(task, "task", TASKS)
        t_end = _number(self.t_end, "t_end", minimum=0.0, unit="s")
        if network.dt is not None:
            if self.dt is not None and abs(_number(self.dt, "dt", minimum=0.0, unit="s")
                                           - network.dt) > 1e-9:
                raise SettingError(f"{{0}} {self.dt!r}: the network is discrete; it steps at "
                                   f"its sampling period {network.dt:g} s (give that or "
                                   "nothing)", "dt")
            dt = float(network.dt)
        else:
            dt = _number(0.01 if self.dt is None else self.dt, "dt", minimum=0.0, unit="s")
        if dt > t_end:
            raise SettingError(f"{{0}} {dt:g}: must be > 0 and <= {{1}} ({t_end:g} s)",
                               "dt", "t_end")
        if dt < MIN_DT:
            raise SettingError(f"{{0}} {dt:g}: must be >= {MIN_DT:g} s (event and "
                               "attack times are matched to 1e-9 s)", "dt")
        noise = dict(self.noise or {})
        try:
            parse_noise(network, noise)
        except InvalidOptionError as exc:
            raise SettingError("{0}: " + _literal(str(exc)), "noise") from None
        noisy = is_noisy(noise)
        if self.seed is not None:
            _number(self.seed, "seed", minimum=0.0, strict=False, integer=True)
            if not noise:
                raise SettingError("{0} seeds the noise generator; give {1} or drop {0}", "seed",
                                   "noise")
        if self.threshold is not None:
            _number(self.threshold, "threshold", minimum=0.0)
        if self.far is not None:
            _number(self.far, "far", minimum=0.0, unit="false alarms per hour")
            if not noisy:
                raise SettingError("{0} needs {1} with a standard deviation > 0 (false "
                                   "alarms need noise)", "far", "noise")
            if self.auto_disconnect:
                raise SettingError("{0} with {1} is not supported: the Monte Carlo runs "
                                   "of {0} are open loop; drop one of them", "far",
                                   "auto_disconnect")
            if self.events:
                raise SettingError("{0} with {1} is not supported: the Monte Carlo runs "
                                   "of {0} are on the connected network; drop one of them",
                                   "far", "events")
        for name in ("runs", "calibration_seconds", "roc", "test"):
            if getattr(self, name) not in (None, False) and self.far is None:
                raise SettingError("{0} applies to the Monte Carlo of {1}; give {1} or "
                                   "drop {0}", name, "far")
        if self.runs is not None:
            _number(self.runs, "runs", minimum=1.0, strict=False, integer=True)
        if self.calibration_seconds is not None:
            _number(self.calibration_seconds, "calibration_seconds", minimum=0.0,
                    unit="seconds of noise")
        if self.test is not None:
            _choice(self.test, "test", TESTS)
            if task != "isolate":
                raise SettingError("{0} chooses the test of isolate; the comparison "
                                   "measures every test", "test")
        if self.roc_horizon is not None:
            if not self.roc:
                raise SettingError("{0} applies to {1}; give {1} or drop {0}",
                                   "roc_horizon", "roc")
            _number(self.roc_horizon, "roc_horizon", minimum=0.0, unit="s")
        if self.restore_after is not None:
            if not self.auto_disconnect:
                raise SettingError("{0} applies to {1} (reconnect after the alarm); give "
                                   "{1} or drop {0}", "restore_after", "auto_disconnect")
            _number(self.restore_after, "restore_after", minimum=0.0, unit="s")
        arm = _number(self.arm_after, "arm_after", minimum=0.0, strict=False, unit="s")
        if arm >= t_end:
            raise SettingError(f"{{0}} {arm:g} is not before {{1}} {t_end:g}: the "
                               "detectors would never be armed; give {0} < {1}",
                               "arm_after", "t_end")
        gamma = _choice(self.gamma, "gamma", GAMMA_MODES)
        after_cut = None if self.after_cut is None else _choice(self.after_cut,
                                                                "after_cut", AFTER_CUT)
        events = tuple(as_list(self.events, "events", single=(Event,)))
        for ev in events:
            if not isinstance(ev, Event):
                raise TypeError(f"events: give Event objects (retro_lmi.timedomain."
                                f"simulate.disconnect/reconnect); got {type(ev).__name__}")
        x0, e0 = (self._initial(network, v, name) for v, name in ((self.x0, "x0"),
                                                                   (self.e0, "e0")))
        if task == "separation":
            for name in ("far", "events", "restore_after", "after_cut"):
                if getattr(self, name) not in (None, ()):
                    raise SettingError("{0}: the separation analysis sets the cut and the "
                                       "mode itself (cut_at, modes); drop {0}", name)
            if self.auto_disconnect:
                raise SettingError("{0}: the separation analysis cuts at the alarm itself "
                                   "(cut_at=None); drop {0}", "auto_disconnect")
            if noise:
                raise SettingError("{0}: the separation analysis is noise-free; drop {0}",
                                   "noise")
        if scenarios is not None:
            self.check_scenarios(scenarios, task)
        return dataclasses.replace(
            self, t_end=t_end, dt=dt, noise=noise, events=events, arm_after=arm,
            gamma=gamma, after_cut=after_cut, x0=x0, e0=e0,
            far=None if self.far is None else float(self.far),
            threshold=None if self.threshold is None else float(self.threshold),
            checked_for=network.name or "network")

    @staticmethod
    def _initial(network: Network, value: InitialValue, name: str) -> np.ndarray:
        try:
            return initial_vector(network, value, name)
        except InvalidOptionError as exc:
            message = str(exc)
            rest = message[len(name):] if message.startswith(name) else ": " + message
            raise SettingError("{0}" + _literal(rest), name) from None

    def check_scenarios(self, scenarios: Sequence[Sequence[Attack]],
                        task: Task = "compare") -> None:
        """The rules that need the attacks (part of :meth:`validate`).

        Parameters
        ----------
        scenarios : sequence of sequence of Attack
            The run's scenarios (:func:`attack_scenarios`).
        task : {"compare", "isolate", "separation"}

        Raises
        ------
        SettingError
        """
        attacked = all(scenarios)
        if self.far is not None and not attacked:
            raise SettingError("{0} needs {1} in every scenario (the delay is measured "
                               "from its start)", "far", "attacks")
        if self.auto_disconnect and not attacked:
            raise SettingError("{0} needs {1} in every scenario (its size normalises "
                               "the test)", "auto_disconnect", "attacks")
        if self.threshold is not None and not any(scenarios):
            raise SettingError("{0} applies to the detection test, which needs {1} (its DC "
                               "gain normalises the test)", "threshold", "attacks")
        if task == "isolate":
            if not attacked:
                raise SettingError("{0}: isolate needs an attack in every scenario",
                                   "attacks")
            measured = [s[0].subsystem for s in scenarios]
            dup = sorted({m for m in measured if measured.count(m) > 1})
            if dup:
                raise SettingError(f"{{0}}: two scenarios attack {', '.join(dup)}; the "
                                   "isolation matrix has one row per attacked subsystem",
                                   "attacks")
            if self.far is not None and any(len(s) > 1 for s in scenarios):
                raise SettingError("{0} measures one attack per scenario (the Monte Carlo "
                                   "runs carry the scenario's attack alone): give "
                                   "single-attack {1}", "far", "attacks")
        if task == "separation" and len(scenarios) == 1:
            a = scenarios[0][0] if scenarios[0] else None
            if a is None or a.kind != "step":
                label = "none" if a is None else repr(a.label)
                raise SettingError(f"{{0}} {_literal(label)}: use a step attack (the attack "
                                   "must continue after the cut)", "attack")
