#!/usr/bin/env python
"""Benchmark of the exact step (:mod:`retro_lmi.exact`, issue 20).

Usage::

    python benchmarks/bench_exact.py [--quick] [--reps R] [--out FILE]

Prints Markdown tables (rows streamed as measured) and, with ``--out``, writes every
measurement as JSON.

Tables
------
(a) Cost of the exact step per block of ``n`` states: exact conversion of the floats
    and :func:`retro_lmi.exact.exact_stability` (characteristic polynomial and Hurwitz
    determinants), for random float matrices (standard normal entries: usually
    unstable, Routh's scheme stops early), near-marginal ones (the same shifted by their
    computed abscissa: every Hurwitz determinant is computed), and a near-marginal
    closed loop with dense algebraic loops (``A + L (I - Z M)^-1 W`` formed exactly,
    ``q = n`` channels: the long denominators of the exact solve). The column
    "model" is :func:`retro_lmi.exact.exact_seconds` (plain / loops), the budget's
    prediction. Median of ``--reps`` runs.
(b) How many strongly connected blocks reach the exact step (the float enclosures
    leave them undecided; distinct blocks) out of the strongly connected sub-networks
    evaluated, by ``check_exact`` on random and
    near-marginal random families of :mod:`retro_lmi.generators` (near-marginal: every
    ``A_i`` shifted by the worst abscissa, so that the worst sub-network's abscissa is
    0 up to the rounding of the shift), with the time of the check with and without the
    exact step.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from typing import Any

import networkx as nx
import numpy as np

from retro_lmi import exact, kernels
from retro_lmi.generators import random_network, random_tree_network
from retro_lmi.resilience import check_exact
from retro_lmi.system import Network, Subsystem

SIZES = (2, 4, 8, 12, 16, 24, 32, 40)


def _median_time(fn: Any, reps: int) -> float:
    ts = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        ts.append(time.perf_counter() - t)
    return statistics.median(ts)


def table_cost(sizes: tuple[int, ...], reps: int, loops_max: int) -> list[dict[str, Any]]:
    rng = np.random.default_rng(20)
    print("\n### (a) exact step per block (seconds, median of "
          f"{reps})\n")
    print("| n | random | near-marginal | verdict | loops (q = n) | model plain | "
          "model loops |")
    print("|---:|---:|---:|:---:|---:|---:|---:|")
    rows = []
    for n in sizes:
        a = rng.standard_normal((n, n))
        shift = float(np.linalg.eigvals(a).real.max())
        b = a - shift * np.eye(n)
        t_rand = _median_time(lambda a=a: exact.exact_stability(exact.fmpq_matrix(a)), reps)
        verdict = exact.exact_stability(exact.fmpq_matrix(b))
        t_marg = _median_time(lambda b=b: exact.exact_stability(exact.fmpq_matrix(b)), reps)
        t_loop = float("nan")
        if n <= loops_max:
            Z = rng.standard_normal((n, n)) * 0.3 / np.sqrt(n)
            L, W = rng.standard_normal((n, n)), rng.standard_normal((n, n))
            phi = np.eye(n) - Z
            acl = a + L @ np.linalg.solve(phi, W)
            acl_shift = float(np.linalg.eigvals(acl).real.max())
            a2 = a - acl_shift * np.eye(n)

            def loop(a2: Any = a2, Z: Any = Z, L: Any = L, W: Any = W, n: int = n) -> int:
                ph = exact.fmpq_matrix(np.eye(n)) - exact.fmpq_matrix(Z)
                m = exact.fmpq_matrix(a2) + exact.fmpq_matrix(L) * ph.solve(
                    exact.fmpq_matrix(W))
                return exact.exact_stability(m)

            t_loop = _median_time(loop, reps)
        row = {"n": n, "random_s": t_rand, "marginal_s": t_marg,
               "marginal_verdict": "stable" if verdict == 1 else "unstable",
               "loops_s": t_loop, "model_s": exact.exact_seconds(n),
               "model_loops_s": exact.exact_seconds(n, loops=True)}
        rows.append(row)
        print(f"| {n} | {t_rand:.2g} | {t_marg:.2g} | {row['marginal_verdict']} | "
              f"{'-' if t_loop != t_loop else f'{t_loop:.2g}'} | {row['model_s']:.2g} | "
              f"{row['model_loops_s']:.2g} |", flush=True)
    return rows


def _shifted(net: Network, shift: float) -> Network:
    """Every ``A_i`` shifted by ``-shift I`` (all closed loops shift the same way)."""
    subs = [Subsystem(s.id, s.A - shift * np.eye(s.n), s.L, s.W, s.C, B=s.B, Z=s.Z, U=s.U,
                      E=s.E, D=s.D) for s in net.subsystems]
    return Network(subs, dict(net.couplings), name=net.name)


class _Counter:
    """Counts the distinct blocks entering the exact step (undecided by the floats),
    by wrapping :func:`retro_lmi.kernels.exact_step_rows`."""

    def __init__(self) -> None:
        self.reached: set[tuple[int, ...]] = set()
        self._orig = kernels.exact_step_rows

    def __enter__(self) -> _Counter:
        orig = self._orig

        def counting(network: Any, rows: Any, bounds: Any, ok: Any, margin: float) -> Any:
            open_ = (bounds.classify(margin) == 0) & ok
            self.reached.update(tuple(int(x) for x in rows[r]) for r in np.nonzero(open_)[0])
            return orig(network, rows, bounds, ok, margin)

        kernels.exact_step_rows = counting  # type: ignore[assignment]
        return self

    def __exit__(self, *exc: Any) -> None:
        kernels.exact_step_rows = self._orig  # type: ignore[assignment]


def families(quick: bool) -> list[tuple[str, Network]]:
    out: list[tuple[str, Network]] = []
    seeds = range(3) if quick else range(6)
    for seed in seeds:
        out.append((f"random G(8, 0.4), order 2, seed {seed}",
                    random_network(nx.gnp_random_graph(8, 0.4, seed=seed), order=2,
                                   coupling=0.5, seed=seed)))
        out.append((f"random G(8, 0.4), loops 0.3, seed {seed}",
                    random_network(nx.gnp_random_graph(8, 0.4, seed=seed), order=2,
                                   coupling=0.5, algebraic=0.3, seed=seed)))
        out.append((f"random tree N=10, seed {seed}",
                    random_tree_network(10, order=2, seed=seed)))
    return out


def table_reach(quick: bool) -> list[dict[str, Any]]:
    print("\n### (b) blocks reaching the exact step (check_exact)\n")
    print("| family | kind | verdict | reached / evaluated | s (exact step) | "
          "s (floats only) | verdict floats only |")
    print("|:---|:---|:---:|---:|---:|---:|:---:|")
    rows = []
    for name, net in families(quick):
        base = check_exact(net)
        for kind, n2 in (("random", net), ("near-marginal", _shifted(net,
                                                                       base.worst_abscissa))):
            with _Counter() as c:
                t = time.perf_counter()
                rep = check_exact(n2)
                t_on = time.perf_counter() - t
            t = time.perf_counter()
            off = check_exact(n2, exact_step=False)
            t_off = time.perf_counter() - t
            row = {"family": name, "kind": kind, "verdict": rep.verdict,
                   "reached": len(c.reached), "evaluated": rep.subsets_checked,
                   "seconds": t_on,
                   "seconds_floats_only": t_off, "verdict_floats_only": off.verdict,
                   "worst_abscissa": rep.worst_abscissa}
            rows.append(row)
            print(f"| {name} | {kind} | {rep.verdict} | {row['reached']} / "
                  f"{row['evaluated']} | "
                  f"{t_on:.3g} | {t_off:.3g} | {off.verdict} |", flush=True)
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    print(f"# bench_exact ({platform.python_version()}, {os.cpu_count()} cores, "
          f"python-flint {__import__('flint').__version__})")
    sizes = SIZES[:5] if args.quick else SIZES
    res = {"cost": table_cost(sizes, args.reps, loops_max=40),
           "reach": table_reach(args.quick)}
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            json.dump(res, fh, indent=1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
