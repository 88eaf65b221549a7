#!/usr/bin/env python
"""Structural evaluation (after) vs whole-matrix evaluation (before), side by side.

Usage::

    python benchmarks/bench_structural.py [--quick] [--repeat R] [--before PATH]
        [--after PATH] [--only TEXT] [--skip TEXT] [--out FILE] [--timeout S] [--blas-threads K]
        [--profile-slower RATIO] [--keep-worktree]

"Before" is commit :data:`BEFORE_COMMIT` (eigenvalues of the whole ``A_cl(I)`` of every
sub-network in brute force and ``verify``), checked out as a git worktree
(``--before``, default ``/tmp/retro_before``). "After" is the HEAD of this script's
repository, also as a worktree (``--after``, default ``/tmp/retro_after``), so that
edits in progress in the shared working tree do not enter (pass the repository root
as ``--after`` to measure its working tree): every sub-network's abscissa is the
maximum over its strongly connected blocks, each enclosed rigorously
(:mod:`retro_lmi.numerics`). A missing folder is created with ``git worktree add
--detach`` and removed again at the end unless ``--keep-worktree``; an existing folder
is used as it is.

The machine may be shared and noisy, so both versions are measured in the same run:
every configuration runs as a small subprocess of the same interpreter with
``PYTHONPATH`` pointing at the old ``src`` and at the new one, alternating (old, new),
(new, old), ... ``--repeat`` times (default 3); the table gives the median (and the
range). Each subprocess builds the network, makes one warm-up call of the same
function on a tiny network of the same family, then times only the call
(``time.perf_counter``) and prints JSON. The gains of the ``verify`` rows are designed
once (``retrofit_design(net).gains``, by the old code) and the same gains are verified
by both versions.

Configurations (the families of ``bench_check.py``)
---------------------------------------------------
* radial feeder ``radial_feeder(N, order=2)``, exact, N = 20, 50, 100 (150 in full mode);
* random tree ``random_network(random_labeled_tree(N, seed=N), order=2, coupling=0.3,
  seed=N)``, exact and brute force, N = 14, 18;
* complete graph ``random_network(K_N, order=1, coupling=0.05, seed=N)``, brute force
  and exact, N = 14, 16, 18;
* one-way cascade of N identical order-2 subsystems with a defective eigenvalue
  ``-0.002`` (couplings ``s(k+1) <- s(k)``), brute force, N = 12, 14: every sub-network
  is block triangular, the exact answer is "holds" with worst abscissa ``-0.002``;
* ``verify_gains`` of the retrofit gains, ``radial_feeder(10)`` by brute force and
  ``radial_feeder(40)`` exact.

``--quick`` keeps one or two sizes per family (a couple of minutes). Both versions use
their own defaults (``margin``: 1e-9 before, 0 after). Two results *agree* when the
verdicts are equal and the worst abscissas match to 1e-9 relative; where a closed form
is known the table says which one is right.
"""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

#: The code before the structural evaluation.
BEFORE_COMMIT = "1ed338e"
DEFAULT_BEFORE = "/tmp/retro_before"
#: Worktree of the HEAD of this script's repository ("after").
DEFAULT_AFTER = "/tmp/retro_after"
#: Marker of the result line a worker prints on stdout.
MARKER = "BENCH_STRUCTURAL_JSON:"
#: Relative tolerance of "the same worst abscissa" (as in ``bench_check.py``).
REL_TOL = 1e-9
#: Defective eigenvalue of the cascade blocks (the closed-form worst abscissa).
CASCADE_LAMBDA = -0.002
DEFAULT_REPEAT = 3
DEFAULT_TIMEOUT = 1200.0
#: Sizes of the networks whose retrofit gains the ``verify`` rows (and their warm-up) use.
VERIFY_SIZES = (3, 10, 40)


# ----------------------------------------------------------------------- configurations
def configurations(quick: bool) -> list[dict[str, Any]]:
    """The measured configurations, in order (``quick``: the reduced set)."""
    out: list[dict[str, Any]] = []

    def add(family: str, n: int, kind: str, in_quick: bool) -> None:
        if quick and not in_quick:
            return
        label = {"radial": "radial feeder", "tree": "random tree", "dense": "complete graph",
                 "cascade": "one-way cascade", "verify": "verify_gains radial feeder"}[family]
        cfg: dict[str, Any] = {"id": f"{family}-{n}-{kind}", "family": family, "n": n,
                               "kind": kind, "label": f"{label} N={n} {kind}"}
        if family == "cascade":
            cfg["reference"] = {"verdict": "holds", "worst_abscissa": CASCADE_LAMBDA,
                                "source": "closed form: block triangular, eigenvalue "
                                          f"{CASCADE_LAMBDA:g} only"}
        out.append(cfg)

    for n in (20, 50, 100, 150):
        add("radial", n, "exact", n <= 50)
    for n in (14, 18):
        for kind in ("exact", "brute"):
            add("tree", n, kind, n == 14)
    for n in (14, 16, 18):
        for kind in ("brute", "exact"):
            add("dense", n, kind, n == 14)
    for n in (12, 14):
        add("cascade", n, "brute", n == 12)
    add("verify", 10, "brute", True)
    add("verify", 40, "exact", False)
    return out


# ------------------------------------------------------------------------------- worker
def _cascade(n: int) -> Any:
    """One-way chain ``s0 -> s1 -> ...`` of identical order-2 subsystems whose ``A`` has
    the defective double eigenvalue :data:`CASCADE_LAMBDA` (as in ``tests/test_verdicts.py``)."""
    from retro_lmi.system import Network, Subsystem

    lam = CASCADE_LAMBDA
    a = [[lam + 1.0, -1.0], [1.0, lam - 1.0]]
    subs = [Subsystem(f"s{k}", a, [[1.0], [0.0]], [[1.0, 0.0]], [[1.0, 0.0]])
            for k in range(n)]
    return Network(subs, {(f"s{k + 1}", f"s{k}"): [[1.0]] for k in range(n - 1)},
                   name=f"one-way cascade N={n}")


def _random_tree(n: int, seed: int) -> Any:
    import networkx as nx

    if hasattr(nx, "random_labeled_tree"):  # networkx >= 3.3
        return nx.random_labeled_tree(n, seed=seed)
    if n <= 2:  # pragma: no cover - old networkx
        return nx.path_graph(n)
    import numpy as np  # pragma: no cover - old networkx

    rng = np.random.default_rng(seed)  # pragma: no cover
    return nx.from_prufer_sequence([int(x) for x in rng.integers(0, n, n - 2)])


def build(family: str, n: int) -> Any:
    """The network of a family and size (the same data for both versions)."""
    import networkx as nx

    from retro_lmi.generators import radial_feeder, random_network

    if family in ("radial", "verify"):
        return radial_feeder(n, order=2)
    if family == "tree":
        return random_network(_random_tree(n, seed=n), order=2, coupling=0.3, seed=n,
                              name=f"random tree N={n}")
    if family == "dense":
        return random_network(nx.complete_graph(n), order=1, coupling=0.05, seed=n,
                              name=f"complete graph N={n}")
    if family == "cascade":
        return _cascade(n)
    raise ValueError(family)


def _fingerprint(net: Any) -> str:
    """Hash of the full network's matrices (both versions must build the same data)."""
    import hashlib

    import numpy as np

    sub = net.subnetwork()
    h = hashlib.sha256()
    for name in ("A", "L", "W", "Z", "C", "M"):
        h.update(np.ascontiguousarray(getattr(sub, name), dtype=float).tobytes())
    return h.hexdigest()[:16]


def _num(x: Any) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def _check_summary(rep: Any) -> dict[str, Any]:
    verdict = getattr(rep, "verdict", None) or ("holds" if rep.holds else "fails")
    return {"verdict": verdict, "holds": bool(rep.holds),
            "worst_abscissa": _num(rep.worst_abscissa),
            "worst_subset": list(rep.worst_subset),
            "smallest_unstable": rep.smallest_unstable,
            "n_unstable": rep.n_unstable, "n_ill_posed": rep.n_ill_posed,
            "n_undecided": getattr(rep, "n_undecided", None),
            "subsets_checked": rep.subsets_checked, "method": rep.method}


def _verify_summary(rep: Any) -> dict[str, Any]:
    designs: dict[str, Any] = {}
    for name, d in rep.results.items():
        status = getattr(d, "status", None) or ("stable" if d.n_unstable == 0 else "unstable")
        designs[name] = {"status": status, "worst_abscissa": _num(d.worst_abscissa),
                         "n_unstable": d.n_unstable,
                         "n_undecided": getattr(d, "n_undecided", None),
                         "subsets_checked": d.subsets_checked,
                         "theorem_max_error": _num(d.theorem_max_error)}
    verdict = getattr(rep, "verdict", None)
    if verdict is None:  # the old CLI's rule (retro-lmi verify at 1ed338e)
        r = rep.results["retrofit"]
        ok = r.stable_everywhere and (r.theorem_max_error or 0) < 1e-6
        verdict = "verified" if ok else "fails"
    retro = designs.get("retrofit", {})
    return {"verdict": verdict, "holds": verdict == "verified",
            "worst_abscissa": retro.get("worst_abscissa"),
            "subsets_checked": retro.get("subsets_checked"),
            "n_ill_posed": rep.n_ill_posed, "method": rep.method, "designs": designs}


def _load_gains(path: str, n: int) -> dict[str, Any]:
    import numpy as np

    with np.load(path) as z:
        prefix = f"{n}/"
        return {k[len(prefix):]: z[k] for k in z.files if k.startswith(prefix)}


def _make_gains(path: str) -> dict[str, Any]:
    """Retrofit gains of ``radial_feeder(n, order=2)`` for :data:`VERIFY_SIZES`."""
    import numpy as np

    from retro_lmi.generators import radial_feeder
    from retro_lmi.observers.designs import retrofit_design

    blob: dict[str, Any] = {}
    for n in VERIFY_SIZES:
        gains = retrofit_design(radial_feeder(n, order=2)).gains
        blob.update({f"{n}/{k}": np.asarray(v, dtype=float) for k, v in gains.items()})
    np.savez(path, **blob)
    return {"arrays": len(blob)}


def run_worker(spec: dict[str, Any]) -> dict[str, Any]:
    """Body of one subprocess: build, warm up, time one call, summarise."""
    import warnings

    import retro_lmi

    where = str(Path(retro_lmi.__file__).resolve())
    expect = str(Path(spec["src"]).resolve())
    if not where.startswith(expect + os.sep):
        raise RuntimeError(f"imported retro_lmi from {where}, expected it under {expect}")
    out: dict[str, Any] = {"retro_lmi_file": where}
    if spec["kind"] == "gains":
        out.update(_make_gains(spec["gains"]))
        return out

    from retro_lmi.resilience import check_brute_force, check_exact
    from retro_lmi.verification import verify_gains

    family, n, kind = spec["family"], spec["n"], spec["kind"]
    if family == "verify":
        def call(net: Any, size: int) -> Any:
            return verify_gains(net, _load_gains(spec["gains"], size), method=kind)
    elif kind == "exact":
        def call(net: Any, size: int) -> Any:
            return check_exact(net)
    else:
        def call(net: Any, size: int) -> Any:
            return check_brute_force(net)

    net = build(family, n)
    out["fingerprint"] = _fingerprint(net)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        call(build(family, 3), 3)  # warm-up: imports, caches, LAPACK start-up
        prof = None
        if spec.get("profile"):
            import cProfile

            prof = cProfile.Profile()
            prof.enable()
        t0 = time.perf_counter()
        rep = call(net, n)
        seconds = time.perf_counter() - t0
        if prof is not None:
            prof.disable()
    out["seconds"] = seconds
    out.update(_verify_summary(rep) if family == "verify" else _check_summary(rep))
    out["warnings"] = sorted({f"{w.category.__name__}: {w.message}" for w in caught})[:10]
    if prof is not None:
        import io
        import pstats

        for key in ("tottime", "cumulative"):
            buf = io.StringIO()
            pstats.Stats(prof, stream=buf).strip_dirs().sort_stats(key).print_stats(
                int(spec["profile"]))
            out[f"profile_{key}"] = buf.getvalue()
    return out


# ------------------------------------------------------------------------------- driver
def _git(repo: Path, *args: str) -> str:
    return subprocess.run(["git", "-C", str(repo), *args], check=True, capture_output=True,
                          text=True).stdout


def ensure_checkout(repo: Path, path: Path, rev: str, option: str) -> bool:
    """Make sure ``path`` holds a checkout with ``src/retro_lmi``: an existing folder is
    used as it is, a missing one becomes a detached git worktree of ``rev``. True when
    this call created it."""
    if path.exists():
        if not (path / "src" / "retro_lmi" / "__init__.py").is_file():
            raise SystemExit(f"{option} {path}: no src/retro_lmi in it")
        return False
    _git(repo, "worktree", "add", "--detach", str(path), rev)
    return True


def remove_worktree(repo: Path, path: Path) -> None:
    """``git worktree remove --force`` (and prune) of a worktree this run created."""
    subprocess.run(["git", "-C", str(repo), "worktree", "remove", "--force", str(path)],
                   check=False, capture_output=True)
    subprocess.run(["git", "-C", str(repo), "worktree", "prune"], check=False,
                   capture_output=True)


def _loadavg() -> list[float] | None:
    try:
        return [round(x, 2) for x in os.getloadavg()]
    except OSError:  # pragma: no cover - not on this platform
        return None


def machine_info() -> dict[str, Any]:
    """Platform, CPU count, Python and numpy versions, date."""
    import numpy as np

    return {"platform": platform.platform(), "python": platform.python_version(),
            "cpu_count": os.cpu_count(), "numpy": np.__version__,
            "date": _dt.datetime.now().astimezone().isoformat(timespec="seconds")}


def _version_info(src: Path) -> dict[str, Any]:
    root = src.parent
    info: dict[str, Any] = {"src": str(src)}
    try:
        info["commit"] = _git(root, "rev-parse", "--short", "HEAD").strip()
        dirty = _git(root, "status", "--porcelain", "--", "src")
        info["dirty_src_files"] = [line[3:] for line in dirty.splitlines()]
    except (subprocess.CalledProcessError, OSError):
        info["commit"] = None
    return info


def run_subprocess(python: str, src: Path, spec: dict[str, Any], *, timeout: float,
                   blas_threads: int) -> dict[str, Any]:
    """One worker run with ``PYTHONPATH=src``; its JSON result, or an ``error`` entry."""
    env = dict(os.environ)
    env["PYTHONPATH"] = str(src)
    if blas_threads > 0:
        for k in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[k] = str(blas_threads)
    spec = {**spec, "src": str(src)}
    cmd = [python, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
    t0 = time.perf_counter()
    try:
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout)
    except subprocess.TimeoutExpired:
        return {"error": f"timeout after {timeout:g} s"}
    wall = time.perf_counter() - t0
    for line in reversed(proc.stdout.splitlines()):
        if line.startswith(MARKER):
            res: dict[str, Any] = json.loads(line[len(MARKER):])
            res["process_wall_s"] = wall
            return res
    tail = (proc.stderr or proc.stdout).strip().splitlines()[-3:]
    return {"error": f"exit {proc.returncode}: " + " | ".join(tail)}


def _close(a: float | None, b: float | None) -> bool:
    if a is None or b is None:
        return a is b
    return abs(a - b) <= REL_TOL * max(1.0, abs(a), abs(b))


def _summary(runs: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in runs if "error" not in r]
    if not ok:
        return {"error": runs[-1]["error"] if runs else "not run"}
    t = [r["seconds"] for r in ok]
    first = ok[0]
    s = {"median_s": statistics.median(t), "min_s": min(t), "max_s": max(t), "n": len(t),
         "verdict": first["verdict"], "worst_abscissa": first["worst_abscissa"],
         "subsets_checked": first.get("subsets_checked"),
         "stable_results": all(r["verdict"] == first["verdict"]
                               and _close(r["worst_abscissa"], first["worst_abscissa"])
                               for r in ok)}
    if "designs" in first:
        s["designs"] = {k: v["status"] for k, v in first["designs"].items()}
    return s


def compare(cfg: dict[str, Any], before: dict[str, Any], after: dict[str, Any]
            ) -> dict[str, Any]:
    """Agreement of the two versions, and which is right where a reference is known."""
    if "error" in before or "error" in after:
        return {"agree": None}
    agree = (before["verdict"] == after["verdict"]
             and _close(before["worst_abscissa"], after["worst_abscissa"]))
    out: dict[str, Any] = {"agree": agree}
    ref = cfg.get("reference")
    if ref is not None:
        for side, s in (("before", before), ("after", after)):
            out[f"{side}_right"] = (s["verdict"] == ref["verdict"] and s["worst_abscissa"]
                                    is not None and abs(s["worst_abscissa"]
                                                        - ref["worst_abscissa"])
                                    <= 1e-6 * abs(ref["worst_abscissa"]))
    return out


# ---------------------------------------------------------------------------- formatting
COLUMNS = ["configuration", "subsets", "before s", "after s", "ratio after/before",
           "verdict before", "verdict after", "worst abscissa before",
           "worst abscissa after", "agree"]


def _md(cells: list[str]) -> str:
    return "| " + " | ".join(cells) + " |"


def _fs(x: float) -> str:
    return f"{x:.3g}" if x < 100 else f"{x:.0f}"


def _time_cell(s: dict[str, Any]) -> str:
    if "error" in s:
        return f"error ({s['error']})"
    if s["n"] == 1:
        return _fs(s["median_s"])
    return f"{_fs(s['median_s'])} [{_fs(s['min_s'])}–{_fs(s['max_s'])}]"


def _verdict_cell(s: dict[str, Any]) -> str:
    if "error" in s:
        return "—"
    text = s["verdict"]
    if "designs" in s:
        bad = [f"{k} {v}" for k, v in s["designs"].items() if v != "stable"]
        text += f" ({', '.join(bad)})" if bad else " (all stable)"
    if not s["stable_results"]:
        text += " [varies between repeats]"
    return text


def _worst_cell(s: dict[str, Any]) -> str:
    if "error" in s:
        return "—"
    w = s["worst_abscissa"]
    return "—" if w is None else f"{w:.9g}"


def format_row(row: dict[str, Any]) -> str:
    b, a, cmp_ = row["before"], row["after"], row["compare"]
    ratio = "—"
    if "error" not in b and "error" not in a and b["median_s"] > 0:
        ratio = f"{a['median_s'] / b['median_s']:.2f}"
    subsets = "—"
    if "error" not in a:
        subsets = f"{a['subsets_checked']:,}" if a["subsets_checked"] is not None else "—"
        if "error" not in b and b["subsets_checked"] != a["subsets_checked"]:
            subsets = f"{b['subsets_checked']:,} / {a['subsets_checked']:,}"
    agree = {True: "yes", False: "**no**", None: "—"}[cmp_["agree"]]
    if "before_right" in cmp_:
        wrong = [side for side in ("before", "after") if not cmp_[f"{side}_right"]]
        ref = row["config"]["reference"]
        agree += (f"; {' and '.join(wrong)} wrong" if wrong else "; both right") + \
            f" ({ref['source']})"
    return _md([row["config"]["label"], subsets, _time_cell(b), _time_cell(a), ratio,
                _verdict_cell(b), _verdict_cell(a), _worst_cell(b), _worst_cell(a), agree])


def write_json_atomic(path: str, data: dict[str, Any]) -> None:
    """Write ``data`` to ``path`` through a temporary file and ``os.replace``."""
    directory = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(prefix=".bench_structural.", suffix=".json.tmp",
                               dir=directory)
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


# ---------------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--quick", action="store_true",
                   help="reduced set of configurations (a couple of minutes)")
    p.add_argument("--repeat", type=int, default=DEFAULT_REPEAT,
                   help=f"runs of each version per configuration (default {DEFAULT_REPEAT})")
    p.add_argument("--before", default=None,
                   help=f"checkout of {BEFORE_COMMIT} (default {DEFAULT_BEFORE}, created "
                        "as a git worktree when missing)")
    p.add_argument("--after", default=None,
                   help=f"checkout of the new code (default {DEFAULT_AFTER}, created as a "
                        "git worktree of the HEAD of this script's repository when "
                        "missing, so that uncommitted edits in progress do not enter; "
                        "pass the repository itself to measure its working tree)")
    p.add_argument("--python", default=sys.executable,
                   help="interpreter of the subprocesses (default: this one)")
    p.add_argument("--only", action="append", default=None,
                   help="only configurations whose id or label contains this text "
                        "(repeatable; ids look like radial-150-exact)")
    p.add_argument("--skip", action="append", default=None,
                   help="leave out configurations whose id or label contains this text "
                        "(repeatable)")
    p.add_argument("--out", default=None, help="write all measurements to this JSON file")
    p.add_argument("--timeout", type=float, default=DEFAULT_TIMEOUT,
                   help=f"seconds per subprocess (default {DEFAULT_TIMEOUT:g})")
    p.add_argument("--blas-threads", type=int, default=1,
                   help="OPENBLAS/OMP/MKL_NUM_THREADS of the subprocesses (default 1; "
                        "0 leaves the environment as it is)")
    p.add_argument("--profile-slower", type=float, default=None, metavar="RATIO",
                   help="profile (cProfile, new code) every configuration whose ratio "
                        "after/before exceeds RATIO")
    p.add_argument("--keep-worktree", action="store_true",
                   help="keep the worktrees this run created (default: removed at the end)")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.repeat < 1:
        p.error("--repeat must be >= 1")
    if not args.timeout > 0:
        p.error("--timeout must be > 0")
    return args


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print a Markdown table.

    Parameters
    ----------
    argv : list of str, optional
        Command-line arguments (default ``sys.argv[1:]``).

    Returns
    -------
    int
        0 when every run finished, 1 when a subprocess failed or timed out, 130 when
        interrupted (partial results are kept in the ``--out`` file).
    """
    args = parse_args(argv)
    if args.worker is not None:
        print(MARKER + json.dumps(run_worker(json.loads(args.worker)), allow_nan=False),
              flush=True)
        return 0

    repo = Path(__file__).resolve().parent.parent
    before_root = Path(args.before or DEFAULT_BEFORE).resolve()
    after_root = Path(args.after or DEFAULT_AFTER).resolve()
    head = _git(repo, "rev-parse", "HEAD").strip()
    created = [p for p, rev, opt in ((before_root, BEFORE_COMMIT, "--before"),
                                     (after_root, head, "--after"))
               if ensure_checkout(repo, p, rev, opt)]
    before_src, after_src = before_root / "src", after_root / "src"
    configs = configurations(args.quick)
    if args.only:
        configs = [c for c in configs if any(t in c["id"] or t in c["label"]
                                             for t in args.only)]
    if args.skip:
        configs = [c for c in configs if not any(t in c["id"] or t in c["label"]
                                                 for t in args.skip)]
    tmpdir = Path(tempfile.mkdtemp(prefix="bench_structural."))
    gains = tmpdir / "gains.npz"
    data: dict[str, Any] = {
        "machine": machine_info(), "load_start": _loadavg(),
        "before": _version_info(before_src), "after": _version_info(after_src),
        "settings": {"quick": args.quick, "repeat": args.repeat, "python": args.python,
                     "blas_threads": args.blas_threads, "timeout_s": args.timeout,
                     "rel_tol": REL_TOL, "only": args.only, "skip": args.skip},
        "complete": False, "rows": [],
    }

    def save() -> None:
        if args.out:
            write_json_atomic(args.out, data)

    info = data["machine"]
    _emit("# Structural evaluation: before vs after")
    _emit()
    _emit(f"Machine: {info['platform']} | os.cpu_count() = {info['cpu_count']} | "
          f"Python {info['python']} | numpy {info['numpy']} | date {info['date']} | "
          f"BLAS threads {args.blas_threads or 'unchanged'}")
    _emit(f"Before: {before_src} ({data['before'].get('commit')}); after: {after_src} "
          f"({data['after'].get('commit')}"
          + (f", uncommitted: {', '.join(data['after']['dirty_src_files'])}"
             if data["after"].get("dirty_src_files") else "") + ")")
    _emit(f"Load average at start (1, 5, 15 min): {data['load_start']}")
    _emit(f"Mode: {'quick' if args.quick else 'full'}; each version runs {args.repeat} "
          "time(s) per configuration, alternating; times are the median [min–max] in "
          "seconds of the call alone (perf_counter, after a warm-up call).")
    _emit()
    failures = 0
    try:
        g = run_subprocess(args.python, before_src, {"kind": "gains", "gains": str(gains)},
                           timeout=args.timeout, blas_threads=args.blas_threads)
        if "error" in g:
            raise SystemExit(f"retrofit gains could not be designed: {g['error']}")
        save()
        _emit(_md(COLUMNS))
        _emit(_md(["---"] * len(COLUMNS)))
        sides = {"before": before_src, "after": after_src}
        for cfg in configs:
            spec = {"family": cfg["family"], "n": cfg["n"], "kind": cfg["kind"],
                    "gains": str(gains)}
            runs: dict[str, list[dict[str, Any]]] = {"before": [], "after": []}
            for r in range(args.repeat):
                order = ("before", "after") if r % 2 == 0 else ("after", "before")
                for side in order:
                    if runs[side] and "error" in runs[side][-1]:
                        continue  # a failed or timed-out version is not repeated
                    runs[side].append(run_subprocess(args.python, sides[side], spec,
                                                     timeout=args.timeout,
                                                     blas_threads=args.blas_threads))
            row: dict[str, Any] = {"config": cfg, "runs": runs,
                                   "before": _summary(runs["before"]),
                                   "after": _summary(runs["after"])}
            fps = {r.get("fingerprint") for side in runs.values() for r in side
                   if "error" not in r}
            row["same_network"] = len(fps) == 1
            row["compare"] = compare(cfg, row["before"], row["after"])
            if "error" in row["before"] or "error" in row["after"]:
                failures += 1
            elif (args.profile_slower is not None
                  and row["after"]["median_s"] > args.profile_slower
                  * row["before"]["median_s"]):
                prof = run_subprocess(args.python, after_src, {**spec, "profile": 15},
                                      timeout=args.timeout,
                                      blas_threads=args.blas_threads)
                row["profile_after"] = {k: v for k, v in prof.items()
                                        if k.startswith("profile_") or k == "error"}
            data["rows"].append(row)
            save()
            _emit(format_row(row) + ("" if row["same_network"] else
                                     " **(networks differ between versions)**"))
    except KeyboardInterrupt:
        data["interrupted"] = True
        data["load_end"] = _loadavg()
        save()
        _emit()
        _emit("Interrupted: partial results kept" + (f" in {args.out}" if args.out else ""))
        return 130
    finally:
        shutil.rmtree(tmpdir, ignore_errors=True)
        if not args.keep_worktree:
            for path in created:
                remove_worktree(repo, path)
    data["load_end"] = _loadavg()
    data["complete"] = True
    data["finished"] = _dt.datetime.now().astimezone().isoformat(timespec="seconds")
    save()
    _emit()
    _emit(f"Load average at end (1, 5, 15 min): {data['load_end']}")
    for row in data["rows"]:
        if "profile_after" in row:
            _emit()
            _emit(f"Profile of the new code, {row['config']['label']} (top by tottime):")
            _emit("```")
            _emit(row["profile_after"].get("profile_tottime",
                                           row["profile_after"].get("error", "")).strip())
            _emit("```")
    if failures:
        _emit(f"**{failures} configuration(s) failed or timed out.**")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
