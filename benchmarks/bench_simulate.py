"""Simulation speed: N order-2 subsystems, 10,000 steps, two topology changes.

Run by hand::

    python benchmarks/bench_simulate.py [--quick]

Prints a Markdown table: first run (discretisations computed) and second run (cached),
for the retrofit and the eq. 2 observer, side by side in one process.
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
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
    ap.add_argument("--quick", action="store_true")
    args = ap.parse_args(argv)
    from retro_lmi.generators import radial_feeder
    from retro_lmi.observers.designs import retrofit_design
    from retro_lmi.timedomain.attacks import parse_attack
    from retro_lmi.timedomain.simulate import Simulator, disconnect, reconnect

    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, numpy {np.__version__}; "
          "shared and noisy")
    print("\n| N | design | states | steps | first run s | cached run s |")
    print("|---|---|---|---|---|---|")
    for N in ([20] if args.quick else [20, 100, 200]):
        net = radial_feeder(N)
        gains = retrofit_design(net).gains
        for design in ("retrofit", "conventional"):
            sim = Simulator(net, gains, design=design, dt=0.001)
            kw = dict(attacks=[parse_attack("s4:r[0]:step:1@1")],
                      events=[disconnect(["s3", "s4", "s5"], 5.0),
                              reconnect(["s3", "s4", "s5"], 8.0)])
            t0 = time.perf_counter()
            res = sim.run(10.0, **kw)
            t1 = time.perf_counter()
            sim.run(10.0, **kw)
            t2 = time.perf_counter()
            states = sim.n + sim.no
            print(f"| {N} | {design} | {states} | {res.t.size - 1:,} | {t1 - t0:.3g} | "
                  f"{t2 - t1:.3g} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
