"""Isolation analysis speed: a radial feeder of N order-2 subsystems, each subsystem
attacked in turn (a unit step on its first reference at 1 s), 10,000 steps per run.

Run by hand::

    python benchmarks/bench_isolate.py [--quick] [--n 100] [--designs zero,retrofit]

Prints a Markdown table per design: wall time of :func:`retro_lmi.timedomain.isolation.isolate`,
runs, seconds per run, and how many first alarms are at the attacked subsystem. The
designs run side by side in one process (the machine is shared and noisy: compare the
rows with each other).
"""

from __future__ import annotations

import argparse
import os
import platform
import time

import numpy as np


def main(argv: list[str] | None = None) -> int:
    """Print the table.

    Parameters
    ----------
    argv : list of str, optional

    Returns
    -------
    int
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="N = 20, 2,000 steps")
    ap.add_argument("--n", type=int, default=100, help="subsystems (default 100)")
    ap.add_argument("--designs", default="zero,conventional,retrofit")
    args = ap.parse_args(argv)
    from retro_lmi.generators import radial_feeder
    from retro_lmi.observers.designs import retrofit_design
    from retro_lmi.timedomain.isolation import isolate

    n = 20 if args.quick else args.n
    t_end, dt = (2.0, 1e-3) if args.quick else (10.0, 1e-3)
    net = radial_feeder(n)
    gains = retrofit_design(net).gains
    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, numpy {np.__version__}; "
          f"load {os.getloadavg()[0]:.1f}; shared and noisy")
    print(f"\nradial_feeder({n}): {net.dims['n']} plant states; t_end {t_end:g} s, dt "
          f"{dt:g} s ({int(round(t_end / dt)):,} steps); each subsystem attacked in turn\n")
    print("| design | scenarios | wall s | s per scenario | correct first alarms |")
    print("|---|---|---|---|---|")
    total = 0.0
    for d in args.designs.split(","):
        t0 = time.perf_counter()
        iso = isolate(net, gains, designs=[d], t_end=t_end, dt=dt)
        wall = time.perf_counter() - t0
        total += wall
        ok = sum(e.correct for e in iso.entries)
        print(f"| {d} | {len(iso.entries)} | {wall:.3g} | {wall / len(iso.entries):.3g} | "
              f"{ok}/{len(iso.entries)} |", flush=True)
    print(f"\ntotal {total:.3g} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
