#!/usr/bin/env python
"""Discrete-time Assumption 1 at scale: the compositional certificates on sampled networks.

Usage::

    python benchmarks/bench_discrete_scale.py [--quick] [--sizes 1000,10000] [--dt 0.05]
        [--blas-threads K] [--out results.json]

For random trees of order-2 units (``random_tree_network``) and radial feeders
(``radial_feeder``), each sampled with zero-order hold at
``--dt`` (``retro_lmi.discretize``), one row per size: ``check_assumption1(method=
"certificate")`` on the discrete network and on the continuous network it was sampled
from, side by side in the same run (ratio discrete / continuous), the route that
decided, the certified margin (``1 - rho`` bound in discrete time), and the time of the
independent audit of the discrete certificate (``retro_lmi.auditor.audit``, exact
rational arithmetic) up to ``--audit-max`` subsystems. Every configuration is measured
once with ``time.perf_counter``; the machine may be shared, so compare the columns of a
row, not rows across runs. ``--quick``: N = 300 and 1,000.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--sizes", default="1000,10000,100000")
    ap.add_argument("--dt", type=float, default=0.05)
    ap.add_argument("--audit-max", type=int, default=10000)
    ap.add_argument("--blas-threads", type=int, default=1)
    ap.add_argument("--out", type=Path)
    args = ap.parse_args()
    if args.blas_threads:
        for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[var] = str(args.blas_threads)
    import warnings

    import retro_lmi as rl
    from retro_lmi.auditor import audit
    from retro_lmi.evidence import build_certificate
    from retro_lmi.generators import radial_feeder, random_tree_network
    from retro_lmi.io import system_to_dict
    from retro_lmi.system import SamplingWarning

    sizes = [300, 1000] if args.quick else [int(x) for x in args.sizes.split(",")]
    rows: list[dict[str, object]] = []
    print(f"dt = {args.dt:g} s (zero-order hold), BLAS threads {args.blas_threads}, "
          f"load {os.getloadavg()[0]:.2f}\n", flush=True)
    print("| family | N | discrete s | continuous s | ratio | decided (discrete) | "
          "certified 1 - rho | audit s |")
    print("|---|---|---|---|---|---|---|---|")
    families = {"random tree": lambda n: random_tree_network(n, seed=0),
                "radial feeder": lambda n: radial_feeder(n)}
    for fam, make in families.items():
        for N in sizes:
            cont = make(N)
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", SamplingWarning)
                t = time.perf_counter()
                disc = rl.discretize(cont, args.dt)
                t_disc = time.perf_counter() - t
            t = time.perf_counter()
            rd = rl.check(disc, "certificate", budget=600)
            sd = time.perf_counter() - t
            t = time.perf_counter()
            rc = rl.check(cont, "certificate", budget=600)
            sc = time.perf_counter() - t
            by = sorted({r["by"] for r in rd.decided_by}) if isinstance(rd.decided_by, list) \
                else [str(rd.decided_by)]
            sa = None
            status = ""
            if rd.holds and N <= args.audit_max:
                cert = build_certificate(disc, rd, margin=0.0)
                t = time.perf_counter()
                res = audit(system_to_dict(disc), cert, budget=None)
                sa = time.perf_counter() - t
                status = res.status
            row = {"family": fam, "N": N, "dt": args.dt, "discretize_s": t_disc,
                   "discrete_s": sd, "continuous_s": sc, "verdict": rd.verdict,
                   "continuous_verdict": rc.verdict, "decided_by": by,
                   "certified_margin": rd.certified_margin, "audit_s": sa,
                   "audit": status}
            rows.append(row)
            cm = "" if rd.certified_margin is None else f"{rd.certified_margin:.4g}"
            audit_txt = "" if sa is None else f"{sa:.3g} ({status})"
            print(f"| {fam} | {N:,} | {sd:.3g} ({rd.verdict}) | {sc:.3g} ({rc.verdict}) | "
                  f"{sd / sc:.2f} | {', '.join(by)} | {cm} | {audit_txt} |", flush=True)
            if args.out:
                tmp = args.out.with_suffix(".tmp")
                tmp.write_text(json.dumps(rows, indent=1))
                tmp.replace(args.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
