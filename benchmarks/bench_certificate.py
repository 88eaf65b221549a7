#!/usr/bin/env python
"""Benchmark of the evidence chain (issue 20): check, certificate file, independent audit.

Usage::

    python benchmarks/bench_certificate.py [--quick] [--out FILE]

Prints one Markdown table, rows streamed as measured. Per network: the route that
decided, the time of the check, of writing the certificate (for an enumeration this
re-encloses every block tightly), of the audit (:func:`retro_lmi.auditor.audit`: exact
rationals and ball arithmetic, no solver), the file size, the audit's status and the
ratio audit / check. Compare rows of one run (the machine is shared and noisy).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

from retro_lmi import evidence
from retro_lmi.auditor import audit
from retro_lmi.generators import radial_feeder, random_tree_network
from retro_lmi.io import load_example, write_system
from retro_lmi.resilience import check_assumption1


def _cases(quick: bool) -> list[tuple[str, Any, str]]:
    out: list[tuple[str, Any, str]] = [
        ("path6", lambda: load_example("path6"), "exact"),
        ("path6", lambda: load_example("path6"), "certificate"),
        ("algebraic_ring3", lambda: load_example("algebraic_ring3"), "certificate"),
        ("radial_feeder(20)", lambda: radial_feeder(20), "exact"),
        ("random_tree(60)", lambda: random_tree_network(60, seed=1), "certificate"),
    ]
    if not quick:
        out += [
            ("radial_feeder(40)", lambda: radial_feeder(40), "exact"),
            ("random_tree(200)", lambda: random_tree_network(200, seed=1), "search"),
            ("radial_feeder(200)", lambda: radial_feeder(200), "certificate"),
        ]
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--out", type=Path)
    args = ap.parse_args(argv)
    print(f"machine: {platform.platform()}, {os.cpu_count()} cores, "
          f"python {platform.python_version()}")
    print()
    print("| network | method | decided by | states | check s | write s | audit s | "
          "file kB | audit | audit / check |")
    print("|---|---|---|---:|---:|---:|---:|---:|---|---:|")
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for name, make, method in _cases(args.quick):
            net = make()
            sysfile = write_system(Path(tmp) / "s.json", net)
            t0 = time.perf_counter()
            rep = check_assumption1(net, method=method, budget=600)
            t1 = time.perf_counter()
            cert = Path(tmp) / "c.json"
            evidence.write_certificate(cert, net, rep, margin=0.0, budget=600)
            t2 = time.perf_counter()
            res = audit(sysfile, cert, budget=600)
            t3 = time.perf_counter()
            row = {"network": name, "method": method, "decided_by": rep.decided_by_text,
                   "states": int(net.offsets["n"][-1]), "check_s": t1 - t0,
                   "write_s": t2 - t1, "audit_s": t3 - t2,
                   "kB": cert.stat().st_size / 1024, "audit": res.status}
            rows.append(row)
            print(f"| {name} | {method} | {row['decided_by'][:40]} | {row['states']} | "
                  f"{row['check_s']:.3g} | {row['write_s']:.3g} | {row['audit_s']:.3g} | "
                  f"{row['kB']:.0f} | {res.status} | "
                  f"{row['audit_s'] / max(row['check_s'], 1e-9):.2g} |", flush=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    return 0 if all(r["audit"] == "valid" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
