"""Naive 2^N-LMI design against retrofit synthesis, and retrofit at scale.

Run by hand (not in CI's critical path)::

    python benchmarks/bench_designs.py            # full tables
    python benchmarks/bench_designs.py --quick    # smoke run (a few seconds)

Every measurement runs in a fresh worker process, so that its wall time and its peak
resident memory (``ru_maxrss``) are its own. The machine is shared and noisy: compare
methods within one run (the ratio column), not across runs.

Tables:

1. radial feeders of order-2 subsystems, N = 2 ... 12 (and as far as the naive design
   goes within ``--naive-budget`` seconds per row): naive (all ``2^N - 1`` subset
   LMIs, fixed decay rate) build and solve time, LMI count and peak memory, next to
   retrofit synthesis by LMI (same decay rate) and by Riccati;
2. retrofit alone for N = 100 ... 10,000 order-2 subsystems (LMI and Riccati routes).
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import multiprocessing as mp
import os
import platform
import resource
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np


def _random_feeder(N: int, seed: int) -> Any:
    import networkx as nx

    from retro_lmi.generators import random_network

    return random_network(nx.path_graph(N), order=2, coupling=0.2, seed=seed,
                          name=f"random feeder N={N}")


def _job(kind: str, N: int, decay: float, seed: int, queue: Any) -> None:
    import warnings

    warnings.simplefilter("ignore")
    from retro_lmi.observers.designs import naive_design, retrofit_design

    net = _random_feeder(N, seed)
    t0 = time.perf_counter()
    try:
        if kind == "naive":
            d = naive_design(net, decay=decay, max_subsystems=64)
        elif kind == "retrofit-lmi":
            d = retrofit_design(net, method="lmi", decay=decay)
        else:
            d = retrofit_design(net, method="riccati")
        out = {"ok": True, "seconds": time.perf_counter() - t0, "build": d.build_seconds,
               "solve": d.solve_seconds, "n_lmis": d.n_lmis, "status": d.status}
    except Exception as exc:  # noqa: BLE001 - report every failure in the table
        out = {"ok": False, "seconds": time.perf_counter() - t0,
               "error": f"{type(exc).__name__}: {str(exc)[:120]}"}
    out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    queue.put(out)


def measure(kind: str, N: int, *, decay: float, seed: int, timeout: float) -> dict[str, Any]:
    """Run one design in a fresh process; return time, memory and status.

    Parameters
    ----------
    kind : {"naive", "retrofit-lmi", "retrofit-riccati"}
    N : int
        Number of subsystems.
    decay : float
        Decay rate required by the LMI designs.
    seed : int
        Seed of the random feeder.
    timeout : float
        Seconds before the worker is killed (reported as a timeout).

    Returns
    -------
    dict
    """
    ctx = mp.get_context("spawn")
    q = ctx.Queue()
    p = ctx.Process(target=_job, args=(kind, N, decay, seed, q))
    t0 = time.perf_counter()
    p.start()
    p.join(timeout)
    if p.is_alive():
        p.kill()
        p.join()
        return {"ok": False, "seconds": time.perf_counter() - t0, "error": "timeout"}
    try:
        return dict(q.get(timeout=5))
    except Exception:  # noqa: BLE001
        return {"ok": False, "seconds": time.perf_counter() - t0,
                "error": f"worker exit code {p.exitcode}"}


def _fmt(r: dict[str, Any], key: str = "seconds") -> str:
    if not r.get("ok"):
        return f"({r.get('error', 'failed')[:30]})"
    return f"{r[key]:.3g}"


def _save(path: Path | None, data: dict[str, Any]) -> None:
    if path is None:
        return
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=1))
    os.replace(tmp, path)


def main(argv: list[str] | None = None) -> int:
    """Print the benchmark tables as Markdown.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        Exit status.
    """
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="smoke run")
    ap.add_argument("--decay", type=float, default=0.05,
                    help="decay rate required by the LMI designs")
    ap.add_argument("--naive-budget", type=float, default=600.0,
                    help="seconds allowed for one naive design")
    ap.add_argument("--out", type=Path, default=None, help="write results JSON here")
    args = ap.parse_args(argv)
    quick = args.quick
    budget = 30.0 if quick else args.naive_budget
    results: dict[str, Any] = {"machine": {
        "platform": platform.platform(), "python": sys.version.split()[0],
        "cpus": os.cpu_count(), "numpy": np.__version__,
        "date": _dt.datetime.now().isoformat(timespec="seconds")}, "crossover": [],
        "scale": []}
    print(f"# retro_lmi design benchmark ({results['machine']['date']})")
    print(f"machine: {results['machine']['platform']}, {os.cpu_count()} CPUs, Python "
          f"{results['machine']['python']}, numpy {np.__version__}; shared and noisy: "
          "compare within a row")
    print(f"\n## Naive (2^N - 1 LMIs) vs retrofit, random feeders of order-2 subsystems, "
          f"decay {args.decay}\n")
    print("| N | naive LMIs | naive build s | naive solve s | naive total s | naive peak MB "
          "| retrofit LMI s | retrofit Riccati s | naive / retrofit-LMI |")
    print("|---|---|---|---|---|---|---|---|---|")
    Ns = [2, 3, 4, 5, 6] if quick else list(range(2, 15))
    naive_alive = True
    for N in Ns:
        nv = (measure("naive", N, decay=args.decay, seed=N, timeout=budget)
              if naive_alive else {"ok": False, "error": "skipped"})
        rl = measure("retrofit-lmi", N, decay=args.decay, seed=N, timeout=budget)
        rr = measure("retrofit-riccati", N, decay=args.decay, seed=N, timeout=budget)
        ratio = (f"{nv['seconds'] / rl['seconds']:.3g}" if nv.get("ok") and rl.get("ok")
                 else "-")
        print(f"| {N} | {2**N - 1:,} | {_fmt(nv, 'build')} | {_fmt(nv, 'solve')} | "
              f"{_fmt(nv)} | {nv.get('maxrss_mb', float('nan')):.0f} | {_fmt(rl)} | "
              f"{_fmt(rr)} | {ratio} |", flush=True)
        results["crossover"].append({"N": N, "naive": nv, "retrofit_lmi": rl,
                                     "retrofit_riccati": rr})
        _save(args.out, results)
        if not nv.get("ok") or nv["seconds"] * 2.5 > budget:
            naive_alive = False
    print("\n## Retrofit alone (order-2 subsystems)\n")
    print("| N | LMI route s | Riccati route s | LMI per subsystem ms | Riccati per subsystem "
          "ms | peak MB (LMI) |")
    print("|---|---|---|---|---|---|")
    for N in ([100, 500] if quick else [100, 1_000, 10_000]):
        rl = measure("retrofit-lmi", N, decay=args.decay, seed=1, timeout=600)
        rr = measure("retrofit-riccati", N, decay=args.decay, seed=1, timeout=600)
        per_l = f"{rl['seconds'] / N * 1e3:.3g}" if rl.get("ok") else "-"
        per_r = f"{rr['seconds'] / N * 1e3:.3g}" if rr.get("ok") else "-"
        print(f"| {N:,} | {_fmt(rl)} | {_fmt(rr)} | {per_l} | {per_r} | "
              f"{rl.get('maxrss_mb', float('nan')):.0f} |", flush=True)
        results["scale"].append({"N": N, "retrofit_lmi": rl, "retrofit_riccati": rr})
        _save(args.out, results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
