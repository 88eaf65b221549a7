#!/usr/bin/env python
"""Scale benchmark: Assumption 1 checks, naive vs retrofit designs, retrofit at scale.

Usage::

    python benchmarks/bench_scale.py [--quick] [--out results.json] [--blas-threads K]

One command measures everything in one run and prints Markdown tables (rows are
streamed as they are measured). With ``--out`` every measurement is written as JSON,
atomically, after each row (an interrupted run keeps what it measured).

Tables
------
(a) Assumption 1, exact check vs brute force (``check_exact`` / ``check_brute_force``):
    radial feeder (``radial_feeder(N, order=2)``), random tree (order 2) and complete
    graph (order 1; brute force with ``jobs=1`` and with ``backend="processes",
    jobs=2``). Brute force never starts when its predicted time exceeds the budget
    (default 60 s): ``previous time * 2^(N - previous N) * N / previous N``. Extra
    radial-feeder rows: the exact check alone for N = 50 ... 300 (full mode; skipped
    when ``previous time * (N / previous N)^5`` exceeds ``--exact-budget``, the cost
    of the exact check on a path grows like N^5: N^2 / 2 segments, eigenvalues of
    up-to-2N x 2N matrices) and N = 1,000 through ``check_assumption1(method="auto")``
    (the certificate route).
(b) Naive design (one LMI problem with all ``2^N - 1`` subset LMIs) vs retrofit
    synthesis (one local LMI per subsystem, and the batched Riccati route), random
    feeders of order-2 subsystems, N = 2 ... 14. Every design runs in a fresh process
    (forked from a server that preloaded the libraries) so that its peak memory
    (``ru_maxrss``) is its own. The naive design stops when the previous naive time
    * 2.5 exceeds its budget (600 s per row).
(c) Retrofit synthesis for N = 1,000 / 10,000 / 100,000 order-2 subsystems: Riccati
    route (batched, serial), LMI route serial, LMI route with ``local_gains(jobs=2)``
    (a process pool) and LMI route on a 2-worker Dask ``LocalCluster``:
    ``local_gains(backend="dask", scheduler=...)`` when the installed retro_lmi has
    that option, else ``retro_lmi.parallel.map_chunks(backend="dask")`` over chunks
    of subsystems, each calling ``lmi_gain`` per subsystem (the output says which).

(d) Assumption 1 at scale (issue 21): the default ``retro-lmi check FILE --budget B
    --json`` on strictly passive units with skew-symmetric coupling (trees and random
    graphs of degree 3, ``passive_network``) and on random trees
    (``random_tree_network``), N = 300, 1,000, 2,000, 10,000 and 100,000 (the last
    with ``--backend dask --jobs 2``, a 2-worker ``LocalCluster``). Each check runs in
    a fresh process; its wall time (interpreter start-up and reading the file
    included) and the peak resident memory of its process tree (polled in /proc every
    50 ms, Dask workers included) are measured, with the route that decided
    (``decided_by``). The "plain loop" column is the baseline of the issue: one cvxpy
    passivity LMI per subsystem (``P > 0``, ``A^T P + P A < 0``, ``P L = W^T``) and
    the check that the coupling is lossless (``M_ij = -M_ji^T``), up to N = 10,000
    (passive families only).

``--quick``: N <= 14 in (a), N <= 6 in (b), N = 1,000 in (c), N <= 1,000 in (d); about
a few minutes.

The machine may be shared and noisy: each configuration is measured once with
``time.perf_counter``; compare the columns of one row, not rows across runs. BLAS
threads are set to ``--blas-threads`` (default 1) before numpy is imported, because on
a loaded 2-core machine multi-threaded BLAS calls on small matrices can be 10-100x
slower and parallel workers would oversubscribe the cores (0 leaves the environment
alone).
"""

from __future__ import annotations

import os
import sys


def _preset_blas_threads(argv: list[str]) -> str:
    """Set the BLAS thread variables from ``--blas-threads`` before numpy loads."""
    value = "1"
    for k, arg in enumerate(argv):
        if arg == "--blas-threads" and k + 1 < len(argv):
            value = argv[k + 1]
        elif arg.startswith("--blas-threads="):
            value = arg.split("=", 1)[1]
    if value != "0":
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            os.environ[var] = value
    return value


if __name__ == "__main__":
    _preset_blas_threads(sys.argv[1:])

import argparse  # noqa: E402
import datetime as _dt  # noqa: E402
import math  # noqa: E402
import multiprocessing as mp  # noqa: E402
import platform  # noqa: E402
import resource  # noqa: E402
import time  # noqa: E402
import warnings  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

import networkx as nx  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_check import (  # noqa: E402
    build,
    connected_subset_count,
    machine_info,
    write_json_atomic,
)

from retro_lmi.generators import radial_feeder, random_network  # noqa: E402
from retro_lmi.resilience import (  # noqa: E402
    check_assumption1,
    check_brute_force,
    check_exact,
)

NS_A = [10, 14, 16, 18, 20, 22]
NS_A_RADIAL_EXACT = [50, 100, 200, 300]
N_AUTO = 1_000
NS_B = list(range(2, 15))
NS_C = [1_000, 10_000, 100_000]
QUICK_MAX_N_A = 14
QUICK_MAX_N_B = 6
BRUTE_BUDGET = 60.0
EXACT_BUDGET = 900.0
NAIVE_BUDGET = 600.0
QUICK_NAIVE_BUDGET = 30.0
DECAY = 0.05  # decay rate required by the LMI designs in (b) (as in bench_designs.py)
DECAY_C = 0.5  # decay rate of the LMI route in (c)
REL_TOL = 1e-9


# ------------------------------------------------------------------------------ utils
def _timed(func: Callable[[], Any]) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = func()
    return out, time.perf_counter() - t0


def _emit(text: str = "") -> None:
    print(text, flush=True)


def _md(cells: list[Any]) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _header(title: str, cols: list[str]) -> None:
    _emit(f"### {title}")
    _emit()
    _emit(_md(cols))
    _emit(_md(["---"] * len(cols)))


def _fs(x: float | None) -> str:
    if x is None or not math.isfinite(x):
        return "—"
    if x >= 100:
        return f"{x:.1f}"
    if x >= 1:
        return f"{x:.2f}"
    if x >= 0.01:
        return f"{x:.3f}"
    return f"{x:.2g}"


def _fi(x: int | None) -> str:
    if x is None:
        return "—"
    return f"{x:,}" if x < 10**12 else f"{x:.3g}"


def _ratio(a: float | None, b: float | None) -> str:
    if a is None or b is None or b <= 0:
        return "—"
    return f"{a / b:.3g}"


def _close(a: float, b: float) -> bool:
    if not (math.isfinite(a) and math.isfinite(b)):
        return a == b
    return abs(a - b) <= REL_TOL * max(1.0, abs(a), abs(b))


def _secs(part: dict[str, Any]) -> float | None:
    return part.get("seconds") if isinstance(part, dict) else None


def _cell(part: dict[str, Any]) -> str:
    if "skipped" in part:
        return f"skipped ({part['skipped']})"
    if "error" in part:
        return f"failed ({part['error'][:40]})"
    return _fs(part["seconds"])


def _report(rep: Any, seconds: float) -> dict[str, Any]:
    return {"seconds": seconds, "subsets": rep.subsets_checked, "holds": rep.holds,
            "worst_abscissa": rep.worst_abscissa if math.isfinite(rep.worst_abscissa)
            else None, "worst_subset": rep.worst_subset, "method": rep.method,
            "notes": rep.notes}


def _agree(*parts: dict[str, Any]) -> bool | None:
    done = [p for p in parts if "seconds" in p]
    if len(done) < 2:
        return None
    a = done[0]
    return all(p["holds"] == a["holds"] and _close(p["worst_abscissa"] or -math.inf,
                                                   a["worst_abscissa"] or -math.inf)
               for p in done[1:])


def _yes(flag: bool | None) -> str:
    return {True: "yes", False: "**NO**", None: "—"}[flag]


class Gate:
    """Predicts the next run from the last one; refuses it above the budget."""

    def __init__(self, budget: float, growth: Callable[[int, int], float]) -> None:
        self.budget = budget
        self.growth = growth
        self.last: tuple[int, float] | None = None

    def skip(self, n: int) -> str | None:
        if self.last is None:
            return None
        n0, t0 = self.last
        est = t0 * self.growth(n0, n)
        if est > self.budget:
            return f"predicted {est:.3g} s > {self.budget:g} s"
        return None

    def record(self, n: int, seconds: float) -> None:
        self.last = (n, seconds)


def _brute_growth(n0: int, n: int) -> float:
    return 2.0 ** (n - n0) * n / n0


def _path_exact_growth(n0: int, n: int) -> float:
    return (n / n0) ** 5


# -------------------------------------------------------------------------- table (a)
def _warm_up() -> None:
    tiny = radial_feeder(3)
    check_exact(tiny)
    check_brute_force(tiny)
    check_brute_force(tiny, backend="processes", jobs=2)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        check_assumption1(radial_feeder(50), method="certificate")


def _exact_gate_skip(subsets: int | None, prev: dict[str, Any] | None, n: int,
                     budget: float) -> str | None:
    if subsets is None or prev is None or not prev.get("subsets"):
        return None
    est = subsets * prev["seconds"] / prev["subsets"] * n / prev["N"]
    if est > budget:
        return f"{subsets:.3g} subsets, predicted {est:.3g} s > {budget:g} s"
    return None


def table_a(family: str, ns: list[int], *, brute_budget: float, data: dict[str, Any],
            save: Callable[[], None]) -> None:
    """Exact vs brute force for one family; both never start above ``brute_budget``
    (the exact check's prediction: subsets known in advance times the previous rate)."""
    titles = {
        "radial": "(a1) Assumption 1, radial feeder: radial_feeder(N, order=2)",
        "tree": "(a2) Assumption 1, random tree: random_network(random labelled tree, "
                "order=2, coupling=0.3, seed=N)",
        "dense": "(a3) Assumption 1, complete graph: random_network(K_N, order=1, "
                 "coupling=0.05, seed=N); exact = brute-force subsets",
    }
    cols = ["N", "exact s", "exact subsets", "brute s (jobs=1)", "brute subsets",
            "brute/exact"]
    if family == "dense":
        cols += ["brute s (processes, jobs=2)", "speedup jobs=2", "brute subsets/s"]
    cols += ["agree", "verdict", "worst abscissa"]
    _header(titles[family], cols)
    rows = data["a"].setdefault(family, [])
    gates = {1: Gate(brute_budget, _brute_growth), 2: Gate(brute_budget, _brute_growth)}
    prev_exact: dict[str, Any] | None = None
    for n in ns:
        net, order = build(family, n)
        expected = connected_subset_count(net)
        row: dict[str, Any] = {"family": family, "N": n, "order": order,
                               "subsets_total": (1 << n) - 1,
                               "exact_subsets_expected": expected}
        skip = _exact_gate_skip(expected, prev_exact, n, brute_budget)
        if skip is None:
            rep, t = _timed(lambda net=net: check_exact(net))
            row["exact"] = _report(rep, t)
            prev_exact = {**row["exact"], "N": n}
        else:
            row["exact"] = {"skipped": skip}
        for jobs in ((1, 2) if family == "dense" else (1,)):
            key = "brute" if jobs == 1 else "brute_jobs2"
            skip = gates[jobs].skip(n)
            if skip is None:
                kw = {} if jobs == 1 else {"backend": "processes", "jobs": 2}
                rep, t = _timed(lambda net=net, kw=kw: check_brute_force(net, **kw))
                gates[jobs].record(n, t)
                row[key] = _report(rep, t)
            else:
                row[key] = {"skipped": skip}
        row["agree"] = _agree(row["exact"], row["brute"], row.get("brute_jobs2", {}))
        ref = next((row[k] for k in ("exact", "brute") if "seconds" in row[k]), None)
        cells = [n, _cell(row["exact"]),
                 _fi(row["exact"].get("subsets", expected)), _cell(row["brute"]),
                 _fi((1 << n) - 1), _ratio(_secs(row["brute"]), _secs(row["exact"]))]
        if family == "dense":
            b2 = row["brute_jobs2"]
            rate = (f"{((1 << n) - 1) / row['brute']['seconds']:,.0f}"
                    if "seconds" in row["brute"] else "—")
            cells += [_cell(b2), _ratio(_secs(row["brute"]), _secs(b2)) + "x"
                      if "seconds" in b2 and "seconds" in row["brute"] else "—", rate]
        cells += [_yes(row["agree"]),
                  "—" if ref is None else ("holds" if ref["holds"] else "fails"),
                  "—" if ref is None or ref["worst_abscissa"] is None
                  else f"{ref['worst_abscissa']:.9f}"]
        rows.append(row)
        save()
        _emit(_md(cells))
    _emit()


def table_a_radial_large(ns: list[int], *, exact_budget: float, auto_n: int | None,
                         data: dict[str, Any], save: Callable[[], None]) -> None:
    _header("(a1') radial feeder, large N: exact check alone, and the auto route",
            ["N", "call", "route that decided", "seconds", "subsets checked",
             "verdict", "worst abscissa", "note"])
    rows = data["a"].setdefault("radial_large", [])
    gate = Gate(exact_budget, _path_exact_growth)
    for n in ns:
        net = radial_feeder(n, order=2)
        row: dict[str, Any] = {"N": n, "call": "check_exact"}
        skip = gate.skip(n)
        if skip is None:
            rep, t = _timed(lambda net=net: check_exact(net))
            gate.record(n, t)
            row["exact"] = _report(rep, t)
            cells = [n, "check_exact", rep.method, _fs(t), _fi(rep.subsets_checked),
                     "holds" if rep.holds else "fails", f"{rep.worst_abscissa:.9f}", ""]
        else:
            row["exact"] = {"skipped": skip}
            cells = [n, "check_exact", "—", f"skipped ({skip})", _fi(n * (n + 1) // 2),
                     "—", "—", "exact cost grows like N^5 on a path"]
        rows.append(row)
        save()
        _emit(_md(cells))
    if auto_n is not None:
        net = radial_feeder(auto_n, order=2)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            rep, t = _timed(lambda: check_assumption1(net, method="auto"))
        row = {"N": auto_n, "call": "check_assumption1(method='auto')",
               "auto": _report(rep, t), "target_s": 60.0}
        rows.append(row)
        save()
        bound = " (certified upper bound)" if rep.worst_is_bound else ""
        _emit(_md([auto_n, "check_assumption1(method='auto')", rep.method, _fs(t),
                   _fi(rep.subsets_checked), "holds" if rep.holds else "fails",
                   f"{rep.worst_abscissa:.6g}{bound}",
                   f"target < 60 s: {'met' if t < 60 else 'missed'}"]))
    _emit()


# -------------------------------------------------------------------------- table (b)
def _random_feeder(n: int, seed: int) -> Any:
    return random_network(nx.path_graph(n), order=2, coupling=0.2, seed=seed,
                          name=f"random feeder N={n}")


def _design_job(kind: str, n: int, decay: float, seed: int, conn: Any) -> None:
    """Runs in a fresh process: one design, its time and this process's peak RSS."""
    warnings.simplefilter("ignore")
    from retro_lmi.observers.designs import naive_design, retrofit_design

    net = _random_feeder(n, seed)
    t0 = time.perf_counter()
    try:
        if kind == "naive":
            d = naive_design(net, decay=decay, max_subsystems=64)
        elif kind == "retrofit-lmi":
            d = retrofit_design(net, method="lmi", decay=decay)
        else:
            d = retrofit_design(net, method="riccati")
        out: dict[str, Any] = {"ok": True, "seconds": time.perf_counter() - t0,
                               "build": d.build_seconds, "solve": d.solve_seconds,
                               "n_lmis": d.n_lmis, "n_riccati": d.n_riccati,
                               "status": d.status}
    except Exception as exc:  # noqa: BLE001 - every failure goes into the table
        out = {"ok": False, "seconds": time.perf_counter() - t0,
               "error": f"{type(exc).__name__}: {str(exc)[:120]}"}
    out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    conn.send(out)
    conn.close()


_CTX: Any = None


def _context() -> Any:
    """A forkserver that preloaded cvxpy and retro_lmi: children start in milliseconds
    and their ``ru_maxrss`` is their own (baseline: the preloaded libraries)."""
    global _CTX
    if _CTX is None:
        ctx = mp.get_context("forkserver")
        ctx.set_forkserver_preload(["__main__", "cvxpy", "retro_lmi.observers.designs"])
        _CTX = ctx
    return _CTX


def measure_design(kind: str, n: int, *, decay: float, seed: int, timeout: float
                   ) -> dict[str, Any]:
    """One design in a fresh process (killed after ``timeout`` seconds)."""
    ctx = _context()
    recv, send = ctx.Pipe(duplex=False)
    p = ctx.Process(target=_design_job, args=(kind, n, decay, seed, send))
    t0 = time.perf_counter()
    p.start()
    send.close()
    if recv.poll(timeout):
        try:
            out = dict(recv.recv())
        except EOFError:
            out = {"ok": False, "seconds": time.perf_counter() - t0,
                   "error": "worker died"}
        p.join(30)
        if p.exitcode is None:
            p.kill()
            p.join()
        if p.exitcode not in (0, None) and out.get("ok"):
            out["exitcode"] = p.exitcode
        return out
    p.kill()
    p.join()
    return {"ok": False, "seconds": time.perf_counter() - t0,
            "error": "timeout" if p.exitcode in (-9, None) else f"exit {p.exitcode}"}


def _dcell(r: dict[str, Any], key: str = "seconds") -> str:
    if "skipped" in r:
        return f"skipped ({r['skipped']})"
    if not r.get("ok"):
        return f"failed ({r.get('error', '?')[:30]})"
    return _fs(r[key])


def table_b(ns: list[int], *, budget: float, data: dict[str, Any],
            save: Callable[[], None]) -> None:
    _header(f"(b) naive (all 2^N - 1 subset LMIs) vs retrofit, random feeders of order-2 "
            f"subsystems, decay {DECAY}; each design in a fresh process",
            ["N", "naive LMIs", "naive build s", "naive solve s", "naive total s",
             "naive peak MB", "retrofit LMI s", "retrofit LMIs", "retrofit LMI peak MB",
             "Riccati s", "Riccati peak MB", "naive / retrofit-LMI",
             "naive / Riccati"])
    rows = data.setdefault("b", [])
    naive_stop: str | None = None
    for n in ns:
        nv = ({"skipped": naive_stop} if naive_stop is not None else
              measure_design("naive", n, decay=DECAY, seed=n, timeout=budget))
        rl = measure_design("retrofit-lmi", n, decay=DECAY, seed=n, timeout=budget)
        rr = measure_design("retrofit-riccati", n, decay=DECAY, seed=n, timeout=budget)
        rows.append({"N": n, "naive": nv, "retrofit_lmi": rl, "retrofit_riccati": rr})
        save()
        ok = nv.get("ok")
        _emit(_md([n, _fi(nv["n_lmis"]) if ok else _fi(2**n - 1), _dcell(nv, "build"),
                   _dcell(nv, "solve"), _dcell(nv),
                   f"{nv['maxrss_mb']:.0f}" if "maxrss_mb" in nv else "—",
                   _dcell(rl), rl.get("n_lmis", "—"),
                   f"{rl['maxrss_mb']:.0f}" if "maxrss_mb" in rl else "—",
                   _dcell(rr), f"{rr['maxrss_mb']:.0f}" if "maxrss_mb" in rr else "—",
                   _ratio(nv["seconds"], rl["seconds"]) if ok and rl.get("ok") else "—",
                   _ratio(nv["seconds"], rr["seconds"]) if ok and rr.get("ok") else "—"]))
        if naive_stop is None:
            if not ok:
                naive_stop = f"N={n} {nv.get('error', 'failed')[:20]}"
            elif nv["seconds"] * 2.5 > budget:
                naive_stop = f"N={n} took {nv['seconds']:.0f} s; x2.5 > {budget:g} s"
    _emit()


# -------------------------------------------------------------------------- table (c)
def _lmi_chunk(network: Any, start: int, stop: int, decay: float) -> list[Any]:
    """Local LMI gains of subsystems ``start..stop-1`` (a map_chunks task)."""
    from retro_lmi.observers.local import lmi_gain

    warnings.simplefilter("ignore")
    out = []
    for s in network.subsystems[start:stop]:
        g = lmi_gain(s.A, s.C, decay=decay, subsystem=s.id)
        out.append((s.id, g.H, g.abscissa))
    return out


def _hurwitz(net: Any, gains: dict[str, Any]) -> tuple[bool, float]:
    A = np.stack([s.A for s in net.subsystems])
    C = np.stack([s.C for s in net.subsystems])
    H = np.stack([gains[s.id] for s in net.subsystems])
    worst = float(np.linalg.eigvals(A + H @ C).real.max())
    return worst < 0, worst


def _max_diff(a: dict[str, Any], b: dict[str, Any]) -> float:
    return max(float(np.abs(np.asarray(a[k]) - np.asarray(b[k])).max()) for k in a)


def table_c(ns: list[int], *, serial_lmi_max: int, data: dict[str, Any],
            save: Callable[[], None]) -> None:
    import distributed

    from retro_lmi.observers.designs import local_gains, retrofit_design
    from retro_lmi.parallel import map_chunks

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        cluster, t_cluster = _timed(lambda: distributed.LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, host="127.0.0.1",
            dashboard_address=None))
    data["c_cluster_start_s"] = t_cluster
    import inspect

    dask_native = "backend" in inspect.signature(local_gains).parameters
    data["c_dask_route"] = ("local_gains(backend='dask')" if dask_native
                            else "parallel.map_chunks(backend='dask') over lmi_gain")
    _emit(f"2-worker Dask LocalCluster started in {t_cluster:.2f} s (not included below). "
          f"LMI route: decay {DECAY_C}; chunk = ceil(N / 16) subsystems (at least 50) "
          "for both parallel columns. `local_gains` runs serially below "
          "2 x chunk_size subsystems, so chunk_size is passed explicitly. Dask column: "
          f"{data['c_dask_route']}.")
    _emit()
    _header("(c) retrofit synthesis at scale, random feeders of order-2 subsystems",
            ["N", "build network s", "Riccati (batched) s", "LMI serial s",
             "LMI processes jobs=2 s", "LMI dask 2 workers s", "speedup processes",
             "speedup dask", "max abs diff of H vs serial", "all A_i + H_i C_i Hurwitz"])
    rows = data.setdefault("c", [])
    try:
        for n in ns:
            net, t_build = _timed(lambda n=n: _random_feeder(n, seed=1))
            row: dict[str, Any] = {"N": n, "build_s": t_build}
            chunk = max(50, -(-n // 16))
            row["chunk_size"] = chunk
            ric, t = _timed(lambda net=net: retrofit_design(net, method="riccati"))
            ok_r, worst_r = _hurwitz(net, ric.gains)
            row["riccati"] = {"seconds": t, "hurwitz": ok_r, "worst_abscissa": worst_r}
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                serial = None
                if n <= serial_lmi_max:
                    serial, t = _timed(lambda net=net: local_gains(net, method="lmi",
                                                                   decay=DECAY_C))
                    row["lmi_serial"] = {"seconds": t}
                else:
                    row["lmi_serial"] = {"skipped": "full mode only"}
                par, t = _timed(lambda net=net, chunk=chunk: local_gains(
                    net, method="lmi", decay=DECAY_C, jobs=2, chunk_size=chunk))
                row["lmi_processes"] = {"seconds": t}
                tasks = [(k, (s, min(n, s + chunk), DECAY_C))
                         for k, s in enumerate(range(0, n, chunk))]

                def run_dask(net: Any = net, tasks: list[Any] = tasks,
                             chunk: int = chunk) -> dict[str, Any]:
                    if dask_native:
                        loc = local_gains(net, method="lmi", decay=DECAY_C, jobs=2,
                                          chunk_size=chunk, backend="dask",
                                          scheduler=cluster.scheduler_address)
                        return {k: g.H for k, g in loc.items()}
                    got: dict[str, Any] = {}
                    for _, part in map_chunks(net, _lmi_chunk, tasks, backend="dask",
                                              scheduler=cluster.scheduler_address,
                                              jobs=2):
                        got.update({sid: H for sid, H, _ in part})
                    return got

                dask_gains, t = _timed(run_dask)
                row["lmi_dask"] = {"seconds": t}
            par_gains = {k: g.H for k, g in par.items()}
            ok_p, _ = _hurwitz(net, par_gains)
            ok_d, _ = _hurwitz(net, dask_gains)
            ref = {k: g.H for k, g in serial.items()} if serial is not None else par_gains
            row["max_diff"] = max(_max_diff(par_gains, ref), _max_diff(dask_gains, ref))
            row["max_diff_vs"] = "serial" if serial is not None else "processes"
            row["hurwitz"] = bool(ok_r and ok_p and ok_d)
            rows.append(row)
            save()
            base = _secs(row["lmi_serial"])
            _emit(_md([_fi(n), _fs(t_build), _fs(row["riccati"]["seconds"]),
                       _cell(row["lmi_serial"]), _fs(row["lmi_processes"]["seconds"]),
                       _fs(row["lmi_dask"]["seconds"]),
                       _ratio(base, row["lmi_processes"]["seconds"]),
                       _ratio(base, row["lmi_dask"]["seconds"]),
                       f"{row['max_diff']:.2g}"
                       + ("" if serial is not None else " (vs processes)"),
                       "yes" if row["hurwitz"] else "**NO**"]))
    finally:
        cluster.close()
    _emit()


# ------------------------------------------------------------------------------- main
NS_D = [300, 1_000, 2_000, 10_000, 100_000]
NS_D_QUICK = [300, 1_000]
#: Table (d): the check's budget, and N from which it runs on a 2-worker Dask cluster.
D_BUDGET = 600.0
D_DASK_FROM = 100_000
D_PLAIN_MAX = 10_000


def _tree_rss(pid: int) -> float:
    """Resident bytes of ``pid`` and every process below it (Linux /proc)."""
    kids: dict[int, list[int]] = {}
    for entry in os.listdir("/proc"):
        if entry.isdigit():
            try:
                with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                    kids.setdefault(int(f.read().rsplit(")", 1)[1].split()[1]), []).append(
                        int(entry))
            except (OSError, ValueError, IndexError):
                continue
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        todo.extend(kids.get(p, []))
        try:
            with open(f"/proc/{p}/status", encoding="ascii") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) * 1024.0
        except OSError:
            pass
    return total


def _run_measured(cmd: list[str], timeout: float) -> dict[str, Any]:
    """Run ``cmd``; wall time, peak RSS of its process tree, exit status, stdout."""
    import json as _json
    import subprocess
    import tempfile

    with tempfile.TemporaryFile("w+") as out:
        t0 = time.perf_counter()
        proc = subprocess.Popen(cmd, stdout=out, stderr=subprocess.PIPE, text=True,
                                start_new_session=True)
        peak = 0.0
        while proc.poll() is None:
            peak = max(peak, _tree_rss(proc.pid))
            if time.perf_counter() - t0 > timeout:
                os.killpg(proc.pid, 9)
                proc.wait()
                return {"error": f"killed after {timeout:g} s", "peak_bytes": peak}
            time.sleep(0.05)
        seconds = time.perf_counter() - t0
        err = proc.stderr.read() if proc.stderr else ""
        out.seek(0)
        text = out.read()
    row: dict[str, Any] = {"seconds": seconds, "peak_bytes": peak, "exit": proc.returncode}
    try:
        row["report"] = _json.loads(text)
    except ValueError:
        row["error"] = (err or text).strip().splitlines()[-1:] or ["no output"]
    return row


def _plain_loop(net: Any) -> tuple[bool, float]:
    """The issue's baseline: per-subsystem passivity LMIs in cvxpy and the lossless
    coupling test; (decided, seconds)."""
    import cvxpy as cp

    t0 = time.perf_counter()
    ok = True
    for s in net.subsystems:
        P = cp.Variable((s.n, s.n), symmetric=True)
        cons = [P >> 1e-6 * np.eye(s.n), s.A.T @ P + P @ s.A << -1e-6 * np.eye(s.n),
                P @ s.L == s.W.T]
        prob = cp.Problem(cp.Minimize(0), cons)
        prob.solve(solver="CLARABEL")
        ok &= prob.status == "optimal"
    for (i, j), M in net.couplings.items():
        back = net.couplings.get((j, i))
        ok &= back is not None and bool(np.allclose(M, -back.T))
    return bool(ok), time.perf_counter() - t0


def table_d(ns: list[int], *, data: dict[str, Any], save: Callable[[], None],
            families_only: str | None = None) -> None:
    """Table (d): the default check at scale (see the module text); ``families_only``:
    comma-separated words, each family whose name starts with one of them."""
    import tempfile

    from retro_lmi import io as rio
    from retro_lmi.generators import passive_network, random_tree_network

    families: list[tuple[str, Callable[[int], Any], bool]] = [
        ("passive tree", lambda n: passive_network(n, topology="tree", seed=1), True),
        ("passive random (degree 3)",
         lambda n: passive_network(n, topology="random", seed=1), True),
        ("random tree", lambda n: random_tree_network(n, seed=1), False),
    ]
    if families_only:
        keep = [w.strip() for w in families_only.split(",") if w.strip()]
        families = [f for f in families if any(f[0].startswith(w) for w in keep)]
    _header("(d) Assumption 1 at scale: default check (fresh process, file read "
            "included)", ["family", "N", "states", "verdict", "decided by", "seconds",
                          "peak memory (MiB)", "plain loop (s)", "ratio to plain loop",
                          "backend"])
    rows = data.setdefault("d", [])
    with tempfile.TemporaryDirectory() as tmp:
        for name, make, passive in families:
            for n in ns:
                net = make(n)
                path = Path(tmp) / f"net{n}.json"
                rio.write_system(path, net)
                plain = _plain_loop(net) if passive and n <= D_PLAIN_MAX else None
                for dask in (False, True) if n >= D_DASK_FROM else (False,):
                    _row_d(name, n, net, path, dask, plain, rows)
                    save()
                del net
    _emit()


def _row_d(name: str, n: int, net: Any, path: Path, dask: bool,
           plain: tuple[bool, float] | None, rows: list[dict[str, Any]]) -> None:
    """One row of table (d): the check of ``path`` in a fresh process."""
    cmd = [sys.executable, "-m", "retro_lmi", "check", str(path), "--budget",
           str(D_BUDGET), "--json", "-q"] + (
        ["--backend", "dask", "--jobs", "2"] if dask else [])
    row = {"family": name, "N": n, "states": net.dims["n"],
           "backend": "dask (2 workers)" if dask else "serial",
           **_run_measured(cmd, D_BUDGET * 1.5)}
    rep = row.get("report") or {}
    by = rep.get("decided_by")
    if isinstance(by, list):
        kinds: dict[str, int] = {}
        for rec in by:
            kinds[rec["by"]] = kinds.get(rec["by"], 0) + 1
        by = ", ".join(f"{k} x{v}" for k, v in kinds.items())
    row["decided_by_text"] = by
    ps = None if plain is None else plain[1]
    if plain is not None:
        row["plain_loop"] = {"decided": plain[0], "seconds": plain[1]}
    rows.append(row)
    _emit(_md([name, _fi(n), _fi(net.dims["n"]),
               rep.get("verdict", row.get("error", "—")), by or "—",
               _fs(row.get("seconds")), _fs(row["peak_bytes"] / 2 ** 20),
               _fs(ps) + ("" if plain is None or plain[0] else " (not decided)"),
               _ratio(row.get("seconds"), ps), row["backend"]]))


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=(__doc__ or "").splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="N <= 14 in (a), N <= 6 in (b), N = 1,000 in (c) (about a minute)")
    p.add_argument("--out", default=None, help="write all measurements to this JSON file")
    p.add_argument("--blas-threads", default="1",
                   help="BLAS threads, set before numpy loads (default 1; 0: unchanged)")
    p.add_argument("--brute-budget", type=float, default=BRUTE_BUDGET,
                   help="never start a brute force predicted to take longer (s)")
    p.add_argument("--exact-budget", type=float, default=EXACT_BUDGET,
                   help="never start an exact check predicted to take longer (s)")
    p.add_argument("--naive-budget", type=float, default=None,
                   help=f"seconds per naive design (default {NAIVE_BUDGET:g}, "
                        f"{QUICK_NAIVE_BUDGET:g} with --quick)")
    p.add_argument("--only", default="abcd", help="tables to run, e.g. 'a' or 'bd'")
    p.add_argument("--ns-d", default=None,
                   help="comma-separated N of table (d) (default 300,1000,2000,10000,"
                        "100000; 300,1000 with --quick)")
    p.add_argument("--families-d", default=None,
                   help="families of table (d) by the start of their names, e.g. "
                        "'passive tree,random tree' (default all)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark; print Markdown tables; return the exit status (130 when
    interrupted, 1 when exact and brute force disagree)."""
    args = parse_args(argv)
    quick = args.quick
    naive_budget = args.naive_budget or (QUICK_NAIVE_BUDGET if quick else NAIVE_BUDGET)
    ns_a = [n for n in NS_A if not quick or n <= QUICK_MAX_N_A]
    ns_b = [n for n in NS_B if not quick or n <= QUICK_MAX_N_B]
    ns_c = NS_C[:1] if quick else NS_C
    info = machine_info()
    import cvxpy
    import scipy

    info.update({
        "scipy": scipy.__version__, "cvxpy": cvxpy.__version__,
        "blas_threads_env": {k: os.environ.get(k) for k in
                             ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")},
        "loadavg_start": os.getloadavg(),
    })
    try:
        import distributed

        info["distributed"] = distributed.__version__
    except ImportError:  # pragma: no cover - optional
        info["distributed"] = None
    data: dict[str, Any] = {"machine": info, "complete": False, "a": {},
                            "settings": {"quick": quick, "ns_a": ns_a, "ns_b": ns_b,
                                         "ns_c": ns_c, "brute_budget": args.brute_budget,
                                         "exact_budget": args.exact_budget,
                                         "naive_budget": naive_budget}}

    def save() -> None:
        if args.out:
            write_json_atomic(args.out, data)

    t_start = time.perf_counter()
    _emit("# retro_lmi scale benchmark")
    _emit()
    _emit(f"Machine: {info['platform']} | os.cpu_count() = {info['cpu_count']} | "
          f"Python {info['python']} | numpy {info['numpy']} | scipy {info['scipy']} | "
          f"cvxpy {info['cvxpy']} | distributed {info['distributed']} | BLAS: "
          f"{info['blas']} | BLAS threads env: "
          f"{info['blas_threads_env']['OPENBLAS_NUM_THREADS'] or 'unset'} | "
          f"load average at start {', '.join(f'{x:.2f}' for x in info['loadavg_start'])}"
          f" | {info['date']}")
    _emit()
    _emit(f"Mode: {'quick' if quick else 'full'}. Brute force never starts when predicted "
          f"> {args.brute_budget:g} s; exact check never when predicted > "
          f"{args.exact_budget:g} s; naive design budget {naive_budget:g} s per row. "
          "One measurement per configuration (time.perf_counter, after a warm-up) on a "
          "possibly shared, noisy machine: compare within a row.")
    _emit()
    try:
        if "a" in args.only:
            _warm_up()
            for family in ("radial", "tree", "dense"):
                table_a(family, ns_a, brute_budget=args.brute_budget, data=data,
                        save=save)
        if "b" in args.only:
            table_b(ns_b, budget=naive_budget, data=data, save=save)
        if "c" in args.only:
            table_c(ns_c, serial_lmi_max=NS_C[-1], data=data, save=save)
        if "d" in args.only:
            ns_d = ([int(x) for x in args.ns_d.split(",")] if args.ns_d else
                    NS_D_QUICK if quick else NS_D)
            table_d(ns_d, data=data, save=save, families_only=args.families_d)
        if "a" in args.only and not quick:
            # last: the longest single measurements (exact check on long paths)
            table_a_radial_large(NS_A_RADIAL_EXACT, exact_budget=args.exact_budget,
                                 auto_n=N_AUTO, data=data, save=save)
    except KeyboardInterrupt:
        data["interrupted"] = True
        save()
        _emit()
        _emit("Interrupted: partial results kept" + (f" in {args.out}" if args.out else ""))
        return 130
    data["complete"] = True
    data["seconds_total"] = time.perf_counter() - t_start
    data["finished"] = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    save()
    disagree = sum(1 for rows in data["a"].values() for r in rows if r.get("agree") is False)
    _emit(f"Total wall time {data['seconds_total']:.0f} s; load average at the end "
          f"{', '.join(f'{x:.2f}' for x in os.getloadavg())}; platform "
          f"{platform.machine()}.")
    if disagree:
        _emit(f"**{disagree} row(s): exact and brute force disagree.**")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
