#!/usr/bin/env python
"""Benchmark of the Assumption 1 search (issue 13) on networks whose truth is known.

Usage::

    python benchmarks/bench_search.py [--quick] [--budget S] [--exact-budget S] [--out FILE]

Cases (:mod:`retro_lmi.generators`; the truth column holds by construction):

* ``tree``: ``random_tree_network(N, order=2)`` (certified: holds), N = 50, 100, 200, 1000;
* ``tree+3 clusters (one way)`` / ``(two-way)``: ``plant_clusters(tree, 3, ...)`` (holds:
  block triangular / small gain; no whole-network block-diagonal certificate exists);
* ``tree+pair``: ``plant_unstable_pair(tree)`` (a pair at the tree's centre: fails);
* ``tree+3 clusters+pair``: an unstable pair planted in cluster 2 (fails);
* ``dense`` / ``dense+pair``: ``dense_network(N, order=1)``, N = 30, 40.

Methods per case: ``search`` (``check_assumption1(method="search")``, when this
retro_lmi has it; otherwise the table says so), ``certificate``
(``method="certificate"``: the whole-network certificates, then the exact check within
the budget) and ``exact`` (``check_exact`` with ``--exact-budget``, N <= 100 only).
Columns: verdict, seconds, LMIs solved and eigenvalue evaluations (from the report's
fields when the method exposes them; the sub-networks evaluated otherwise), what
decided. ``--quick``: N = 50 and 100 trees, N = 30 dense, short budgets.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from typing import Any

from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import (
    dense_network,
    plant_clusters,
    plant_unstable_pair,
    random_tree_network,
)
from retro_lmi.resilience import check_assumption1, check_exact
from retro_lmi.system import Network

TREE_N = [50, 100, 200, 1000]
DENSE_N = [30, 40]
QUICK_TREE_N = [50, 100]
QUICK_DENSE_N = [30]
EXACT_MAX_N = 100
COLUMNS = ["case", "N", "truth", "method", "verdict", "seconds", "LMIs", "eig evals",
           "certified_margin", "decided by"]
#: Report keys (``to_dict()``) that may carry the counts, first match wins.
LMI_KEYS = ("lmis_solved", "n_lmis", "lmis", "lmi_count", "cones")
EIG_KEYS = ("eig_evaluations", "eigenvalue_evaluations", "n_eig", "eig_evals")


def cases(tree_n: list[int], dense_n: list[int]) -> list[tuple[str, str, Callable[[], Network]]]:
    """``(case, truth, build)`` for every benchmark network."""
    out: list[tuple[str, str, Callable[[], Network]]] = []
    for n in tree_n:
        def tree(n: int = n) -> Network:
            return random_tree_network(n, seed=n)

        def clusters(n: int = n, one_way: bool = True) -> Network:
            return plant_clusters(random_tree_network(n - 9, seed=n), 3, one_way=one_way,
                                  seed=n)

        out += [
            (f"tree N={n}", "holds", tree),
            (f"tree+3 clusters (one way) N={n}", "holds", clusters),
            (f"tree+3 clusters (two-way) N={n}", "holds",
             lambda n=n: clusters(n, one_way=False)),
            (f"tree+pair N={n}", "fails", lambda n=n: plant_unstable_pair(tree(n))[0]),
            (f"tree+3 clusters+pair N={n}", "fails",
             lambda n=n: plant_unstable_pair(clusters(n, one_way=False), ("c2_1", "c2_2"))[0]),
        ]
    for n in dense_n:
        out += [(f"dense N={n}", "holds", lambda n=n: dense_network(n, seed=n)),
                (f"dense+pair N={n}", "fails",
                 lambda n=n: dense_network(n, seed=n, unstable_pair=True))]
    return out


def search_available() -> bool:
    """Whether ``check_assumption1`` accepts ``method="search"``."""
    from retro_lmi.generators import radial_feeder

    try:
        check_assumption1(radial_feeder(2), method="search", budget=10)  # type: ignore[arg-type]
    except InvalidOptionError:
        return False
    return True


def _count(d: dict[str, Any], keys: tuple[str, ...], fallback: Any) -> Any:
    for k in keys:
        if d.get(k) is not None:
            return d[k]
    return fallback


def run(method: str, net: Network, budget: float) -> dict[str, Any]:
    """One measurement: verdict, seconds, counts, decided by."""
    t0 = time.perf_counter()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        if method == "exact":
            rep = check_exact(net, budget=budget)
        else:
            rep = check_assumption1(net, method=method, budget=budget)  # type: ignore[arg-type]
    sec = time.perf_counter() - t0
    d = rep.to_dict()
    lmis = _count(d, LMI_KEYS, "-")
    if lmis == "-" and method == "exact":
        lmis = 0
    elif lmis == "-" and method == "certificate":  # Lyapunov (Z = 0), then dissipativity
        lmis = int(not net.has_algebraic_loops) + int(d.get("decided_by") !=
                                                      "block-diagonal Lyapunov certificate")
    eigs = _count(d, EIG_KEYS, d.get("subsets_checked"))
    by = d.get("decided_by")
    if isinstance(by, list):
        kinds = sorted({str(r.get("by")) for r in by})
        by = f"{len(by)} parts: " + ", ".join(kinds)
    return {"verdict": rep.verdict, "seconds": sec, "LMIs": lmis, "eig evals": eigs,
            "decided by": by or rep.reason[:60], "certified_margin": d.get("certified_margin")}


def _row(vals: list[Any]) -> str:
    def fmt(v: Any) -> str:
        return f"{v:.3g}" if isinstance(v, float) else str(v)
    return "| " + " | ".join(fmt(v) for v in vals) + " |"


def _save(path: str, rows: list[dict[str, Any]]) -> None:
    fd, tmp = tempfile.mkstemp(dir=os.path.dirname(os.path.abspath(path)) or ".")
    with os.fdopen(fd, "w") as f:
        json.dump(rows, f, indent=1)
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--budget", type=float, default=None,
                    help="seconds per search / certificate run (default 180; quick 60)")
    ap.add_argument("--exact-budget", type=float, default=None,
                    help="seconds per exact run (default 60; quick 10)")
    ap.add_argument("--out", default=None, help="write the rows as JSON (atomically)")
    ap.add_argument("--methods", default="search,certificate,exact",
                    help="comma-separated subset of search, certificate, exact")
    args = ap.parse_args(argv)
    budget = args.budget or (60.0 if args.quick else 180.0)
    ebudget = args.exact_budget or (10.0 if args.quick else 60.0)
    have_search = search_available()
    print(f"# bench_search ({'quick' if args.quick else 'full'}): python "
          f"{platform.python_version()}, {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f}, {time.strftime('%Y-%m-%d %H:%M')}")
    print(f"budget {budget:g} s (search, certificate), {ebudget:g} s (exact, N <= {EXACT_MAX_N})")
    if not have_search:
        print("note: this retro_lmi has no method='search' (issue 13 not merged): only the "
              "baselines run")
    print()
    print(_row(COLUMNS))
    print(_row(["---"] * len(COLUMNS)))
    wanted = [m.strip() for m in args.methods.split(",") if m.strip()]
    bad = [m for m in wanted if m not in ("search", "certificate", "exact")]
    if bad:
        ap.error(f"--methods: unknown {', '.join(bad)}")
    methods = [m for m in wanted if m != "search" or have_search]
    rows: list[dict[str, Any]] = []
    agree = True
    tree_n = QUICK_TREE_N if args.quick else TREE_N
    dense_n = QUICK_DENSE_N if args.quick else DENSE_N
    for case, truth, build in cases(tree_n, dense_n):
        net = build()
        for method in methods:
            if method == "exact" and net.N > EXACT_MAX_N:
                continue
            r = run(method, net, ebudget if method == "exact" else budget)
            r.update(case=case, N=net.N, truth=truth, method=method)
            if r["verdict"] not in ("undecided", truth):
                agree = False
            rows.append(r)
            print(_row([r[c] for c in COLUMNS]), flush=True)
            if args.out:
                _save(args.out, rows)
    print(f"\nload at the end {os.getloadavg()[0]:.1f}; every decided verdict matches the "
          f"truth: {'yes' if agree else 'NO'}")
    return 0 if agree else 1


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        sys.exit(130)
