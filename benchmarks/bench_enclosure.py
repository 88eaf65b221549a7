"""Cost of the rigorous abscissa enclosures against the plain eigenvalue loop (issue 21).

The exact route (:func:`retro_lmi.resilience.check_exact`) encloses the spectral
abscissa of every strongly connected sub-network. On a path of ``N`` subsystems these
are the ``N (N + 1) / 2`` intervals, batched by block size. This benchmark times, on
the *same* closed-loop stacks (the route's own chunks and batches):

* ``bounds``: :func:`retro_lmi.kernels.bounds_where` (that is
  :func:`retro_lmi.numerics.abscissa_bounds` on the well-posed rows), the enclosure
  work of the route;
* ``eigvals``: the plain ``np.linalg.eigvals`` of the same stack;

interleaved batch by batch (the order alternates; each batch is timed ``--reps``
times and the median kept), so that the load of a shared machine hits both alike.
With ``--route`` it also times the whole route, ``check_exact(network, budget=None)``,
against the plain loop that builds the same blocks and calls ``eigvals`` (each timed
``--reps`` times, alternating, medians).

It prints one Markdown table (one row per network: the times, the ratio
``bounds / eigvals`` and, with ``--route``, the route ratio) and one table of the
tiers of :func:`~retro_lmi.numerics.abscissa_bounds` that decided the blocks.

::

    .venv/bin/python benchmarks/bench_enclosure.py [--quick] [--full] [--route]
        [--seeds 0 1 2] [--reps 3]

Default: paths of 50 and 100 order-2 subsystems and 50 order-3 ones, seeds 0, 1, 2.
``--quick``: N = 30 only. ```--full`` adds N = 200 (order 2: ~30 times the N = 100 work)
and N = 100 order 3.
"""

from __future__ import annotations

import os

# one BLAS thread unless asked otherwise: on a shared 2-core machine a threaded
# OpenBLAS spins against the other load and makes eigvals 10-100 times slower at random
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import statistics  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections import Counter  # noqa: E402
from collections.abc import Callable  # noqa: E402
from typing import Any  # noqa: E402

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402

from retro_lmi import numerics  # noqa: E402
from retro_lmi.generators import random_network  # noqa: E402
from retro_lmi.kernels import bounds_where, closed_loop_batches  # noqa: E402
from retro_lmi.resilience import check_exact  # noqa: E402
from retro_lmi.resilience.routes import EXACT_CHUNK  # noqa: E402
from retro_lmi.resilience.runner import _cost_chunks  # noqa: E402
from retro_lmi.subsets import strongly_connected_subsets  # noqa: E402


def _median_time(fn: Callable[[], Any], reps: int) -> float:
    out = []
    for _ in range(reps):
        t = time.perf_counter()
        fn()
        out.append(time.perf_counter() - t)
    return statistics.median(out)


def _batches(net: Any) -> list[Any]:
    """The closed-loop batches of the exact route (its chunks, then its batches)."""
    subsets = list(strongly_connected_subsets(net.graph))
    out = []
    for chunk in _cost_chunks(net, subsets, EXACT_CHUNK):
        out.extend(closed_loop_batches(net, chunk, rtol=numerics.WELL_POSED_RTOL))
    return out


def kernel_row(net: Any, reps: int, margin: float = 0.0) -> dict[str, Any]:
    """Enclosures vs eigvals on the route's own stacks, interleaved per batch."""
    batches = _batches(net)
    t_bounds = t_eig = 0.0
    codes: Counter[int] = Counter()
    for k, b in enumerate(batches):
        ok = b.well_posed
        stack = b.A_cl[ok]
        def enc(b: Any = b) -> Any:
            return bounds_where(b.A_cl, b.well_posed, b.scale, margin)

        def eig(stack: Any = stack) -> Any:
            return np.linalg.eigvals(stack)

        if k % 2:
            te, tb = _median_time(eig, reps), _median_time(enc, reps)
        else:
            tb, te = _median_time(enc, reps), _median_time(eig, reps)
        t_bounds += tb
        t_eig += te
    # tier counts and verdicts (one more untimed pass)
    numerics._TIER_COUNTS = Counter()
    try:
        for b in batches:
            bd = bounds_where(b.A_cl, b.well_posed, b.scale, margin)
            codes.update(bd.classify(margin)[b.well_posed].tolist())
        tiers = dict(numerics._TIER_COUNTS)
    finally:
        numerics._TIER_COUNTS = None
    blocks = sum(int(b.well_posed.sum()) for b in batches)
    return {"blocks": blocks, "batches": len(batches), "bounds": t_bounds,
            "eigvals": t_eig, "ratio": t_bounds / t_eig, "tiers": tiers,
            "stable": codes[numerics.STABLE], "unstable": codes[numerics.UNSTABLE],
            "undecided": codes[numerics.UNDECIDED]}


def route_row(net: Any, reps: int) -> dict[str, float]:
    """check_exact vs building the same blocks and calling eigvals (alternating)."""
    subsets = list(strongly_connected_subsets(net.graph))

    def route() -> None:
        check_exact(net, budget=None)

    def plain() -> None:
        for chunk in _cost_chunks(net, subsets, EXACT_CHUNK):
            for b in closed_loop_batches(net, chunk, rtol=numerics.WELL_POSED_RTOL):
                np.linalg.eigvals(b.A_cl[b.well_posed])

    tr, tp = [], []
    for k in range(reps):
        order = (route, plain) if k % 2 == 0 else (plain, route)
        for fn in order:
            t = time.perf_counter()
            fn()
            (tr if fn is route else tp).append(time.perf_counter() - t)
    r, p = statistics.median(tr), statistics.median(tp)
    return {"route": r, "plain": p, "route_ratio": r / p}


def _use_baseline(path: str) -> None:
    """Route the kernels' enclosures through another copy of numerics.py (the "before"
    column of a comparison)."""
    import importlib.util

    from retro_lmi import kernels

    spec = importlib.util.spec_from_file_location("numerics_baseline", path)
    assert spec is not None and spec.loader is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules["numerics_baseline"] = mod
    spec.loader.exec_module(mod)
    kernels.abscissa_bounds = mod.abscissa_bounds  # type: ignore[attr-defined]
    print(f"baseline enclosures: {path}")


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True,
                              check=False).stdout.strip()
    except OSError:  # pragma: no cover
        return " ".join(f"{x:.2f}" for x in os.getloadavg())


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--full", action="store_true")
    ap.add_argument("--route", action="store_true", help="also time check_exact end to end")
    ap.add_argument("--seeds", type=int, nargs="*", default=[0, 1, 2])
    ap.add_argument("--reps", type=int, default=3)
    ap.add_argument("--baseline", type=str, default=None,
                    help="time the abscissa_bounds of this copy of numerics.py instead")
    ap.add_argument("--sizes", type=str, default=None,
                    help="comma-separated N:order pairs, e.g. 100:2,50:3")
    args = ap.parse_args(argv)
    if args.baseline:
        _use_baseline(args.baseline)
    if args.sizes:
        cases = [tuple(int(x) for x in s.split(":")) for s in args.sizes.split(",")]
    elif args.quick:
        cases = [(30, 2), (30, 3)]
    else:
        cases = [(50, 2), (100, 2), (50, 3)]
        if args.full:
            cases += [(100, 3), (200, 2)]
    print(f"load before: {_load()}\n")
    head = "| N | order | seed | blocks | bounds s | eigvals s | ratio |"
    sep = "|---|---|---|---|---|---|---|"
    if args.route:
        head += " check_exact s | build+eigvals s | route ratio |"
        sep += "---|---|---|"
    print(head + " stable/unstable/undecided |")
    print(sep + "---|")
    tier_rows = []
    ratios: dict[tuple[int, int], list[float]] = {}
    for n, order in cases:
        for seed in args.seeds:
            net = random_network(nx.path_graph(n), order=order, seed=seed)
            row = kernel_row(net, args.reps)
            line = (f"| {n} | {order} | {seed} | {row['blocks']} | {row['bounds']:.3f} | "
                    f"{row['eigvals']:.3f} | {row['ratio']:.2f} |")
            ratios.setdefault((n, order), []).append(row["ratio"])
            if args.route:
                rr = route_row(net, args.reps)
                line += f" {rr['route']:.3f} | {rr['plain']:.3f} | {rr['route_ratio']:.2f} |"
            line += f" {row['stable']}/{row['unstable']}/{row['undecided']} |"
            print(line, flush=True)
            tier_rows.append((n, order, seed, row["tiers"]))
    print("\nMedian ratio bounds/eigvals: " + ", ".join(
        f"N={n} order {o}: {statistics.median(v):.2f}" for (n, o), v in ratios.items()))
    names = sorted({k for *_, t in tier_rows for k in t})
    print("\nTier that decided each block (abscissa_bounds):\n")
    print("| N | order | seed | " + " | ".join(names) + " |")
    print("|---|---|---|" + "---|" * len(names))
    for n, order, seed, t in tier_rows:
        print(f"| {n} | {order} | {seed} | " + " | ".join(str(t.get(k, 0)) for k in names)
              + " |")
    print(f"\nload after: {_load()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
