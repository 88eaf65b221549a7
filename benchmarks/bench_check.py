#!/usr/bin/env python
"""Benchmark of the Assumption 1 checks: exact vs brute force (vs certificate).

Usage::

    python benchmarks/bench_check.py [--quick] [--jobs J] [--budget SECONDS] [--out FILE]

Prints Markdown tables (rows are streamed as they are measured) and, with ``--out``,
writes every measurement as JSON (atomically, rewritten after each row, so that an
interrupted run keeps what it measured).

Tables
------
(a) radial feeder ``radial_feeder(N, order=2)``: exact, brute force, and the
    certificate route (``check_assumption1(method="certificate")``) and the bare LMI
    (``lyapunov_certificate``).
(b) random tree ``random_network(tree, order=2, coupling=0.3)``.
(c) complete graph ``random_network(K_N, order=1, coupling=0.05)``: every subset is
    connected, so exact and brute force evaluate the same ``2^N - 1`` subsets; this
    measures raw throughput (subsets/s).
(d) exact check with ``jobs=1`` and ``jobs=2`` side by side (radial feeder).

Skipping rules
--------------
* Brute force runs only while the previous brute-force time of the same table is
  ``< budget / 4`` and the estimate ``previous time * 2^(N - previous N)`` is
  ``<= budget`` (and ``N <= 30``, the library's refusal limit).
* The exact check is skipped when its number of subsets is known in advance (trees:
  a product formula; complete graphs: ``2^N - 1``) and ``subsets * (seconds per subset
  of the previous exact row)`` exceeds ``10 * budget``. Larger subsets cost more, so
  this estimate is a lower bound. With ``--quick`` the limit is ``1 * budget``.

Each configuration is measured once with ``time.perf_counter`` after one warm-up call
of every method on a tiny network.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import sys
import tempfile
import time
import warnings
from collections.abc import Callable
from typing import Any

import networkx as nx
import numpy as np

from retro_lmi import resilience
from retro_lmi.generators import radial_feeder, random_network
from retro_lmi.resilience import (
    check_assumption1,
    check_brute_force,
    check_exact,
    lyapunov_certificate,
)
from retro_lmi.system import Network

FULL_N = {
    "radial": [10, 20, 50, 100, 150, 200],
    "tree": [10, 14, 18, 20, 50, 100],
    "dense": [8, 12, 16, 18, 20, 22],
}
JOBS_N_FULL = [100, 200]
JOBS_N_QUICK = [20]
QUICK_MAX_N = 20
#: ``--quick`` also stops the complete graph at N = 18 (N = 20 alone takes ~25 s there).
QUICK_MAX_N_FAMILY = {"dense": 18}
QUICK_BUDGET = 10.0
DEFAULT_BUDGET = 60.0
#: ``check_brute_force`` refuses larger networks by default.
BRUTE_MAX_N = 30
#: The exact check is skipped when its lower-bound estimate exceeds this times the budget
#: (full mode; 1 with ``--quick``, to keep the smoke test short).
EXACT_LIMIT_FACTOR = 10.0
QUICK_EXACT_LIMIT_FACTOR = 1.0
#: Same tolerance as the library's "worst abscissa" ties.
REL_TOL = 1e-9
EXACT_CHUNK = int(getattr(resilience, "EXACT_CHUNK", 4096))

TITLES = {
    "radial": "(a) radial feeder: radial_feeder(N, order=2)",
    "tree": "(b) random tree: random_network(random labelled tree, order=2, coupling=0.3, "
            "seed=N)",
    "dense": "(c) complete graph: random_network(K_N, order=1, coupling=0.05, seed=N) "
             "(exact = brute force subsets: raw throughput)",
    "jobs": "(d) exact check, jobs=1 vs jobs=2 (radial feeder, order 2)",
}
BASE_COLUMNS = ["family", "N", "order", "exact (s)", "exact subsets", "brute (s)",
                "brute subsets (2^N-1)", "brute/exact", "agree", "worst abscissa"]
EXTRA_COLUMNS = {
    "radial": ["cert check (s)", "LMI (s)", "cert decided"],
    "tree": [],
    "dense": ["exact subsets/s", "brute subsets/s"],
}


# ----------------------------------------------------------------------------- machine
def _blas_info() -> str:
    parts: list[str] = []
    try:
        cfg = np.show_config(mode="dicts")  # numpy >= 1.25
        blas = (cfg or {}).get("Build Dependencies", {}).get("blas", {})
        if blas:
            parts.append(f"{blas.get('name', '?')} {blas.get('version', '')}".strip())
    except Exception:  # pragma: no cover - old numpy or unexpected layout
        pass
    try:
        import threadpoolctl  # optional
    except ImportError:
        pass
    else:
        for lib in threadpoolctl.threadpool_info():
            if lib.get("user_api") == "blas":
                parts.append(f"threadpoolctl: {lib.get('internal_api')} "
                             f"{lib.get('version')} threads={lib.get('num_threads')}")
    threads = [f"{k}={os.environ[k]}" for k in
               ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS")
               if k in os.environ]
    if threads:
        parts.append(" ".join(threads))
    return "; ".join(parts) or "unknown"


def machine_info() -> dict[str, Any]:
    """Platform, CPU count, library versions, BLAS and date."""
    return {
        "platform": platform.platform(),
        "python": platform.python_version(),
        "cpu_count": os.cpu_count(),
        "numpy": np.__version__,
        "networkx": nx.__version__,
        "blas": _blas_info(),
        "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds"),
    }


# ---------------------------------------------------------------------------- networks
def _random_tree(n: int, seed: int) -> nx.Graph:
    if hasattr(nx, "random_labeled_tree"):  # networkx >= 3.3
        return nx.random_labeled_tree(n, seed=seed)
    if n <= 2:  # pragma: no cover - old networkx
        return nx.path_graph(n)
    rng = np.random.default_rng(seed)  # pragma: no cover - old networkx
    return nx.from_prufer_sequence([int(x) for x in rng.integers(0, n, n - 2)])


def build(family: str, n: int) -> tuple[Network, int]:
    """Network of a family and size, with its subsystem order."""
    if family == "radial":
        return radial_feeder(n, order=2), 2
    if family == "tree":
        return random_network(_random_tree(n, seed=n), order=2, coupling=0.3, seed=n,
                              name=f"random tree N={n}"), 2
    if family == "dense":
        return random_network(nx.complete_graph(n), order=1, coupling=0.05, seed=n,
                              name=f"complete graph N={n}"), 1
    raise ValueError(family)


def connected_subset_count(network: Network) -> int | None:
    """Number of subsets the exact check evaluates, when cheaply known (else None).

    Trees: ``sum_v f(v)`` with ``f(v) = prod_children (1 + f(c))`` (subtrees rooted at
    ``v``); complete graphs: ``2^N - 1``.
    """
    if not network.is_symmetric:
        return None
    g = nx.Graph(network.graph.to_undirected())
    g.remove_edges_from(nx.selfloop_edges(g))
    n = g.number_of_nodes()
    if n == 0:
        return 0
    if g.number_of_edges() == n * (n - 1) // 2:
        return (1 << n) - 1
    if not nx.is_tree(g):
        return None
    root = next(iter(g.nodes))
    parent: dict[Any, Any] = {root: None}
    for u, v in nx.dfs_edges(g, root):
        parent[v] = u
    f: dict[Any, int] = {}
    for v in reversed(list(nx.dfs_preorder_nodes(g, root))):
        prod = 1
        for c in g[v]:
            if c != parent[v]:
                prod *= 1 + f[c]
        f[v] = prod
    return sum(f.values())


# --------------------------------------------------------------------------- measuring
def _timed(func: Callable[[], Any]) -> tuple[Any, float]:
    t0 = time.perf_counter()
    out = func()
    return out, time.perf_counter() - t0


def _finite(x: float | None) -> float | None:
    if x is None or not math.isfinite(x):
        return None
    return float(x)


def _close(a: float, b: float) -> bool:
    if not (math.isfinite(a) and math.isfinite(b)):
        return a == b
    return abs(a - b) <= REL_TOL * max(1.0, abs(a), abs(b))


def warm_up(jobs: int) -> None:
    """One call of every method on a tiny network (imports, caches, BLAS start-up)."""
    tiny = radial_feeder(3, order=2)
    check_exact(tiny, jobs=jobs)
    check_brute_force(tiny, jobs=jobs)
    lyapunov_certificate(tiny)
    check_assumption1(tiny, method="certificate")
    check_exact(random_network(nx.complete_graph(3), order=1, coupling=0.05, seed=0))


class BruteGate:
    """Decides whether the next brute force of a table may start."""

    def __init__(self, budget: float) -> None:
        self.budget = budget
        self.last: tuple[int, float] | None = None
        self.stopped: str | None = None

    def reason_to_skip(self, n: int) -> str | None:
        if n > BRUTE_MAX_N:
            return f"N > {BRUTE_MAX_N}"
        if self.stopped is not None:
            return self.stopped
        if self.last is None:
            return None
        n0, t0 = self.last
        if t0 >= self.budget / 4:
            self.stopped = f"previous {t0:.3g} s >= budget/4"
            return self.stopped
        est = t0 * 2.0 ** (n - n0)
        if est > self.budget:
            self.stopped = f"estimate {est:.3g} s > budget"
            return self.stopped
        return None

    def record(self, n: int, seconds: float) -> None:
        self.last = (n, seconds)


def measure_row(family: str, n: int, *, jobs: int, budget: float, gate: BruteGate,
                prev_exact: dict[str, Any] | None,
                exact_limit_factor: float = EXACT_LIMIT_FACTOR) -> dict[str, Any]:
    """Measure one row (exact, brute force, and for radial feeders the certificate)."""
    net, order = build(family, n)
    total = (1 << n) - 1
    expected = connected_subset_count(net)
    row: dict[str, Any] = {"family": family, "N": n, "order": order,
                           "states": net.dims["n"], "subsets_total": total,
                           "exact_subsets_expected": expected, "jobs": jobs}
    # exact
    skip_exact = None
    if expected is not None and prev_exact is not None and prev_exact.get("subsets"):
        per = prev_exact["seconds"] / prev_exact["subsets"]
        est = expected * per
        row["exact_estimate_s"] = est
        if est > exact_limit_factor * budget:
            skip_exact = (f"{expected:.3g} subsets, estimate >= {est:.3g} s "
                          f"> {exact_limit_factor:g} x budget")
    exact = None
    if skip_exact is None:
        exact, t = _timed(lambda: check_exact(net, jobs=jobs))
        row["exact"] = {"seconds": t, "subsets": exact.subsets_checked,
                        "holds": exact.holds,
                        "worst_abscissa": _finite(exact.worst_abscissa),
                        "worst_subset": exact.worst_subset}
    else:
        row["exact"] = {"skipped": skip_exact}
    # brute force
    skip_brute = gate.reason_to_skip(n)
    brute = None
    if skip_brute is None:
        brute, t = _timed(lambda: check_brute_force(net, jobs=jobs,
                                                    max_subsystems=BRUTE_MAX_N))
        gate.record(n, t)
        row["brute"] = {"seconds": t, "subsets": brute.subsets_checked,
                        "holds": brute.holds,
                        "worst_abscissa": _finite(brute.worst_abscissa)}
    else:
        row["brute"] = {"skipped": skip_brute}
    if exact is not None and brute is not None:
        row["agree"] = bool(exact.holds == brute.holds
                            and _close(exact.worst_abscissa, brute.worst_abscissa))
        row["ratio_brute_over_exact"] = row["brute"]["seconds"] / row["exact"]["seconds"]
    # certificate (radial feeder table only)
    if family == "radial":
        with warnings.catch_warnings(record=True) as caught:
            # cvxpy warns about the unvectorised block-diagonal P for large N; keep the
            # tables clean and record the messages in the JSON instead
            warnings.simplefilter("always")
            rep, t = _timed(lambda: check_assumption1(net, method="certificate", jobs=jobs))
            cert, tl = _timed(lambda: lyapunov_certificate(net))
        row["certificate"] = {
            "check_seconds": t, "decided_by": rep.method, "holds": rep.holds,
            "bound": _finite(rep.worst_abscissa), "lmi_seconds": tl,
            "lmi_holds": cert.holds, "lmi_solver": cert.solver,
            "lmi_decay_bound": _finite(cert.decay_bound),
            "warnings": sorted({f"{w.category.__name__}: {w.message}" for w in caught}),
        }
        if exact is not None:
            row["certificate"]["agrees_with_exact"] = bool(rep.holds == exact.holds)
    return row


def measure_jobs(n: int, jobs_list: list[int],
                 on_partial: Callable[[dict[str, Any]], None] | None = None
                 ) -> dict[str, Any]:
    """Exact check of ``radial_feeder(n, order=2)`` for several ``jobs`` values.

    ``on_partial`` is called with the (incomplete) row after each ``jobs`` value.
    """
    net, order = build("radial", n)
    row: dict[str, Any] = {"family": "radial", "N": n, "order": order,
                           "subsets": connected_subset_count(net), "runs": {},
                           "complete": False}
    row["chunks"] = math.ceil((row["subsets"] or 0) / EXACT_CHUNK)
    reports = {}
    for j in jobs_list:
        rep, t = _timed(lambda j=j: check_exact(net, jobs=j))
        reports[j] = rep
        row["runs"][str(j)] = {"seconds": t, "holds": rep.holds,
                               "worst_abscissa": _finite(rep.worst_abscissa),
                               "subsets": rep.subsets_checked}
        if on_partial is not None:
            on_partial(row)
    row["complete"] = True
    first = reports[jobs_list[0]]
    row["agree"] = all(r.holds == first.holds and _close(r.worst_abscissa,
                                                         first.worst_abscissa)
                       for r in reports.values())
    return row


# -------------------------------------------------------------------------- formatting
def _fs(x: float | None) -> str:
    if x is None:
        return "—"
    if x >= 100:
        return f"{x:.1f}"
    if x >= 1:
        return f"{x:.2f}"
    return f"{x:.4f}"


def _fi(x: int | None) -> str:
    if x is None:
        return "—"
    return f"{x:,}" if x < 10**12 else f"{x:.3g}"


def _rate(part: dict[str, Any]) -> str:
    if "seconds" not in part or part["seconds"] <= 0:
        return "—"
    return f"{part['subsets'] / part['seconds']:,.0f}"


def _md_row(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def format_row(row: dict[str, Any]) -> str:
    ex, br = row["exact"], row["brute"]
    if "skipped" in ex:
        ex_t = f"skipped ({ex['skipped']})"
        ex_n = _fi(row.get("exact_subsets_expected"))
        worst = br.get("worst_abscissa")
    else:
        ex_t, ex_n, worst = _fs(ex["seconds"]), _fi(ex["subsets"]), ex["worst_abscissa"]
    br_t = f"skipped ({br['skipped']})" if "skipped" in br else _fs(br["seconds"])
    ratio = row.get("ratio_brute_over_exact")
    agree = {True: "yes", False: "**NO**", None: "—"}[row.get("agree")]
    cells = [row["family"], str(row["N"]), str(row["order"]), ex_t, ex_n, br_t,
             _fi(row["subsets_total"]), "—" if ratio is None else f"{ratio:.2f}", agree,
             "—" if worst is None else f"{worst:.9f}"]
    if row["family"] == "radial":
        c = row["certificate"]
        bound = "—" if c["bound"] is None else f"{c['bound']:.3f}"
        route = c["decided_by"] + (f", bound {bound}" if c["decided_by"] == "certificate"
                                   else "")
        cells += [_fs(c["check_seconds"]), _fs(c["lmi_seconds"]), route]
    elif row["family"] == "dense":
        cells += [_rate(ex), _rate(br)]
    return _md_row(cells)


def table_header(family: str) -> str:
    cols = BASE_COLUMNS + EXTRA_COLUMNS[family]
    return "\n".join([f"### {TITLES[family]}", "", _md_row(cols),
                      _md_row(["---"] * len(cols))])


def jobs_header(jobs_list: list[int]) -> str:
    cols = ["family", "N", "order", "exact subsets", f"chunks ({EXACT_CHUNK} subsets)"]
    cols += [f"jobs={j} (s)" for j in jobs_list]
    cols += [f"speedup jobs={j}" for j in jobs_list[1:]] + ["agree"]
    return "\n".join([f"### {TITLES['jobs']}", "", _md_row(cols),
                      _md_row(["---"] * len(cols))])


def format_jobs_row(row: dict[str, Any], jobs_list: list[int]) -> str:
    runs = row["runs"]
    base = runs[str(jobs_list[0])]["seconds"]
    cells = [row["family"], str(row["N"]), str(row["order"]), _fi(row["subsets"]),
             str(row["chunks"])]
    cells += [_fs(runs[str(j)]["seconds"]) for j in jobs_list]
    cells += [f"{base / runs[str(j)]['seconds']:.2f}x" for j in jobs_list[1:]]
    cells.append("yes" if row["agree"] else "**NO**")
    return _md_row(cells)


# ------------------------------------------------------------------------------ output
def write_json_atomic(path: str, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".bench_check.", suffix=".json.tmp", dir=directory)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            json.dump(data, fh, indent=2, allow_nan=False)
            fh.write("\n")
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def _emit(text: str = "") -> None:
    print(text, flush=True)


# -------------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help=f"only N <= {QUICK_MAX_N} (complete graph: N <= 18) and a "
                        f"{QUICK_BUDGET:g} s budget (CI smoke test, ~15 s)")
    p.add_argument("--jobs", type=int, default=1,
                   help="worker processes for the tables (a)-(c) (default 1)")
    p.add_argument("--budget", type=float, default=None,
                   help=f"brute-force budget in seconds (default {DEFAULT_BUDGET:g}, "
                        f"{QUICK_BUDGET:g} with --quick)")
    p.add_argument("--out", default=None, help="write all measurements to this JSON file")
    args = p.parse_args(argv)
    if args.jobs < 1:
        p.error("--jobs must be >= 1")
    if args.budget is not None and not args.budget > 0:
        p.error("--budget must be > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print Markdown tables.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default: ``sys.argv[1:]``): ``--quick``, ``--jobs J``,
        ``--budget SECONDS``, ``--out FILE``.

    Returns
    -------
    int
        Exit status: 0 when every comparison agreed, 1 when a verdict or worst
        abscissa disagreed, 130 when interrupted (partial results are kept in the
        ``--out`` file).

    Notes
    -----
    Every configuration is measured once (``time.perf_counter``, after a warm-up call
    of every method on a tiny network). The machine may be shared and noisy: compare
    methods within a row rather than across runs.
    """
    args = parse_args(argv)
    budget = args.budget if args.budget is not None else (
        QUICK_BUDGET if args.quick else DEFAULT_BUDGET)
    n_lists = {fam: [n for n in ns
                     if not args.quick or n <= QUICK_MAX_N_FAMILY.get(fam, QUICK_MAX_N)]
               for fam, ns in FULL_N.items()}
    jobs_n = JOBS_N_QUICK if args.quick else JOBS_N_FULL
    jobs_list = [1, 2] + ([args.jobs] if args.jobs > 2 else [])
    exact_factor = QUICK_EXACT_LIMIT_FACTOR if args.quick else EXACT_LIMIT_FACTOR

    info = machine_info()
    data: dict[str, Any] = {
        "machine": info,
        "settings": {"quick": args.quick, "jobs": args.jobs, "budget_s": budget,
                     "n_lists": n_lists, "jobs_n": jobs_n, "jobs_list": jobs_list,
                     "exact_limit_factor": exact_factor, "rel_tol": REL_TOL},
        "complete": False,
        "tables": {"radial": [], "tree": [], "dense": [], "jobs": []},
    }

    def save() -> None:
        if args.out:
            write_json_atomic(args.out, data)

    _emit("# retro_lmi Assumption 1 check benchmark")
    _emit()
    _emit(f"Machine: {info['platform']} | os.cpu_count() = {info['cpu_count']} | "
          f"Python {info['python']} | numpy {info['numpy']} | networkx {info['networkx']} "
          f"| BLAS: {info['blas']} | date {info['date']}")
    _emit()
    _emit(f"Mode: {'quick' if args.quick else 'full'}, jobs = {args.jobs}, "
          f"brute-force budget = {budget:g} s (exact skipped above an estimated "
          f"{exact_factor:g} x budget). Each configuration is measured once on a "
          "possibly shared, noisy machine: compare methods side by side within a row, "
          "not across runs. Times are wall clock (time.perf_counter) after a warm-up.")
    _emit()
    disagreements = 0
    try:
        warm_up(args.jobs)
        save()
        for family in ("radial", "tree", "dense"):
            _emit(table_header(family))
            gate = BruteGate(budget)
            prev_exact: dict[str, Any] | None = None
            for n in n_lists[family]:
                row = measure_row(family, n, jobs=args.jobs, budget=budget, gate=gate,
                                  prev_exact=prev_exact, exact_limit_factor=exact_factor)
                if "seconds" in row["exact"]:
                    prev_exact = row["exact"]
                if row.get("agree") is False or (
                        row.get("certificate", {}).get("agrees_with_exact") is False):
                    disagreements += 1
                data["tables"][family].append(row)
                save()
                _emit(format_row(row))
            _emit()
        _emit(jobs_header(jobs_list))
        for n in jobs_n:
            partial: list[dict[str, Any]] = data["tables"]["jobs"]

            def keep(r: dict[str, Any], partial: list[dict[str, Any]] = partial) -> None:
                if not partial or partial[-1] is not r:
                    partial.append(r)
                save()

            row = measure_jobs(n, jobs_list, on_partial=keep)
            if not row["agree"]:
                disagreements += 1
            keep(row)
            _emit(format_jobs_row(row, jobs_list))
        _emit()
    except KeyboardInterrupt:
        data["interrupted"] = True
        save()
        _emit()
        _emit("Interrupted: partial results kept" + (f" in {args.out}" if args.out else ""))
        return 130
    data["complete"] = True
    data["finished"] = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    save()
    if disagreements:
        _emit(f"**{disagreements} comparison(s) disagreed.**")
        return 1
    _emit("All comparisons agreed.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
