"""Discrete time against continuous time: what the time base costs (issue 23).

Two tables, each comparing the two time bases side by side in one run (alternating,
medians of ``--reps``), so that the load of a shared machine hits both alike:

1. Enclosures: :func:`retro_lmi.numerics.radius_bounds` (discrete, ``rho - 1``) against
   :func:`retro_lmi.numerics.abscissa_bounds` (continuous) on the same random stacks,
   scaled so that about half the blocks are stable in each time base; the last columns
   give the blocks each tier decided (from one more, untimed, call of each).
2. Assumption 1: ``check_exact`` on a continuous radial feeder and on the same feeder
   sampled at 10 ms (``retro_lmi.discretize``, ZOH), and the discrete route's verdict
   against the continuous one.

::

    .venv/bin/python benchmarks/bench_discrete.py [--quick] [--reps 3]
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import platform  # noqa: E402
import statistics  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import numpy as np  # noqa: E402

from retro_lmi import numerics  # noqa: E402
from retro_lmi.generators import radial_feeder  # noqa: E402
from retro_lmi.numerics import UNDECIDED, abscissa_bounds, radius_bounds  # noqa: E402
from retro_lmi.resilience import check_exact  # noqa: E402
from retro_lmi.system import discretize  # noqa: E402


def _timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    t0 = time.perf_counter()
    out = fn()
    return time.perf_counter() - t0, out


def _pair(a: Callable[[], Any], b: Callable[[], Any], reps: int
          ) -> tuple[float, float, Any, Any]:
    ta, tb, ra, rb = [], [], None, None
    for k in range(reps):
        for first in ((a, b) if k % 2 == 0 else (b, a)):
            t, r = _timed(first)
            if first is a:
                ta.append(t)
                ra = r
            else:
                tb.append(t)
                rb = r
    return statistics.median(ta), statistics.median(tb), ra, rb


def _tiers(fn: Callable[[], Any]) -> str:
    """The blocks each tier of one call decided (``numerics._TIER_COUNTS``)."""
    old = numerics._TIER_COUNTS
    numerics._TIER_COUNTS = Counter()
    try:
        fn()
        tiers = dict(numerics._TIER_COUNTS)
    finally:
        numerics._TIER_COUNTS = old
    return ", ".join(f"{k.removeprefix('radius_')} {v}" for k, v in sorted(tiers.items()))


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:  # pragma: no cover - not on this platform
        return "load average unknown"


def main(argv: list[str] | None = None) -> int:
    """Print the two tables.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--reps", type=int, default=3)
    args = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    shapes = [(2000, 4), (500, 12), (100, 40)] if not args.quick else [(500, 4), (100, 12)]
    print(f"{platform.platform()}, {os.cpu_count()} CPUs, numpy {np.__version__}, "
          f"OPENBLAS_NUM_THREADS={os.environ.get('OPENBLAS_NUM_THREADS')}, {_load()}")
    print()
    print("| blocks x states | radius_bounds s | abscissa_bounds s | ratio | undecided "
          "(disc / cont) | tiers (disc) | tiers (cont) |")
    print("|---|---|---|---|---|---|---|")
    for b, d in shapes:
        base = rng.standard_normal((b, d, d)) / np.sqrt(d)
        disc = base * 1.0                # rho near 1 for about half
        cont = base - 0.8 * np.eye(d)    # abscissa near 0 for about half
        td, tc, bd, bc = _pair(lambda disc=disc: radius_bounds(disc),
                               lambda cont=cont: abscissa_bounds(cont), args.reps)
        ud = int(np.sum(bd.classify() == UNDECIDED))
        uc = int(np.sum(bc.classify() == UNDECIDED))
        tiers_d = _tiers(lambda disc=disc: radius_bounds(disc))
        tiers_c = _tiers(lambda cont=cont: abscissa_bounds(cont))
        print(f"| {b} x {d} | {td:.3g} | {tc:.3g} | {td / tc:.2f} | {ud} / {uc} | "
              f"{tiers_d} | {tiers_c} |")
    print()
    print("| network | continuous s | sampled 10 ms s | ratio | verdicts |")
    print("|---|---|---|---|---|")
    for N in ([8, 12] if args.quick else [8, 12, 16]):
        net = radial_feeder(N)
        sampled = discretize(net, 0.01)
        tc, td, rc, rd = _pair(lambda net=net: check_exact(net, budget=None),
                               lambda s=sampled: check_exact(s, budget=None), args.reps)
        print(f"| radial feeder N={N} | {tc:.3g} | {td:.3g} | {td / tc:.2f} | "
              f"{rc.verdict} / {rd.verdict} |")
    print()
    print(f"end: {_load()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
