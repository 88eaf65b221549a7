#!/usr/bin/env python
"""Snapshot the numbers the CLI prints, and compare two snapshots (refactor guard).

Usage::

    python benchmarks/snapshot_outputs.py --write DIR      # run the commands, store JSON
    python benchmarks/snapshot_outputs.py --compare A B    # numbers equal? (rtol 1e-9)

The commands: ``check``, ``design`` (four methods), ``verify`` and ``simulate`` with an
attack, noise and a false-alarm rate, on the bundled examples and the CIGRE feeder
(``grid cigre-lv``), each with ``--json``. Timing keys (``*seconds*``, ``*_s``,
``elapsed``), paths and versions are left out of the comparison; every other number must
agree to ``rtol``, every string and boolean exactly. Exit status 0 when equal, 1 with a
list of the differences.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

CLI = [sys.executable, "-m", "retro_lmi"]
SKIP = ("seconds", "elapsed", "time_s", "_s\"", "path", "output", "version", "eta")


def _commands(tmp: Path) -> list[tuple[str, list[str]]]:
    out: list[tuple[str, list[str]]] = []
    sys_cigre = str(tmp / "cigre.json")
    out.append(("grid_cigre", ["grid", "cigre-lv", "-o", sys_cigre, "--json"]))
    systems = {"cigre": [sys_cigre]}
    from retro_lmi import io as rio

    for ex in ("path6", "algebraic_ring3", "fragile3", "illposed3"):
        path = tmp / f"{ex}.json"
        rio.write_system(path, rio.load_example(ex))
        systems[ex] = [str(path)]
    for name, src in systems.items():
        out.append((f"check_{name}", ["check", *src, "--json"]))
    for name in ("cigre", "path6", "algebraic_ring3"):
        src = systems[name]
        for method in ("retrofit", "conventional", "zero", "naive"):
            g = str(tmp / f"{name}_{method}.json")
            out.append((f"design_{name}_{method}", ["design", *src, "--method", method,
                                                     "-o", g, "--json"]))
        g = str(tmp / f"{name}_retrofit.json")
        out.append((f"verify_{name}", ["verify", *src, g, "--json"]))
    g = str(tmp / "cigre_retrofit.json")
    out.append(("simulate_cigre", ["simulate", sys_cigre, g, "--attack",
                                   "dg4:r[0]:step:1@1", "--t-end", "6", "--json", "-q"]))
    out.append(("simulate_cigre_noise", ["simulate", sys_cigre, g, "--attack",
                                         "dg4:r[0]:step:1@1", "--t-end", "6", "--noise",
                                         "y=0.01", "--seed", "3", "--far", "1",
                                         "--runs", "4", "--json", "-q"]))
    return out


def write(dest: Path) -> int:
    dest.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory() as tmpd:
        for key, args in _commands(Path(tmpd)):
            proc = subprocess.run(CLI + args, capture_output=True, text=True, cwd=tmpd)
            try:
                doc = json.loads(proc.stdout) if proc.stdout.strip() else None
            except json.JSONDecodeError:
                doc = {"stdout": proc.stdout}
            (dest / f"{key}.json").write_text(json.dumps(
                {"args": args[:1], "exit": proc.returncode, "out": doc,
                 "stderr_first": proc.stderr.strip().split("\n")[0] if proc.stderr else ""},
                indent=1, sort_keys=True))
            print(f"{key}: exit {proc.returncode}")
    return 0


def _diff(a: object, b: object, where: str, rtol: float, out: list[str]) -> None:
    if any(s in where.lower() for s in SKIP):
        return
    if isinstance(a, dict) and isinstance(b, dict):
        for k in sorted(set(a) | set(b)):
            if k not in a or k not in b:
                out.append(f"{where}.{k}: only in {'B' if k not in a else 'A'}")
            else:
                _diff(a[k], b[k], f"{where}.{k}", rtol, out)
    elif isinstance(a, list) and isinstance(b, list):
        if len(a) != len(b):
            out.append(f"{where}: length {len(a)} != {len(b)}")
        for i, (x, y) in enumerate(zip(a, b, strict=False)):
            _diff(x, y, f"{where}[{i}]", rtol, out)
    elif isinstance(a, bool) or isinstance(b, bool) or isinstance(a, str):
        if a != b:
            out.append(f"{where}: {a!r} != {b!r}")
    elif isinstance(a, int | float) and isinstance(b, int | float):
        fa, fb = float(a), float(b)
        if not (math.isclose(fa, fb, rel_tol=rtol, abs_tol=1e-300)
                or (math.isnan(fa) and math.isnan(fb))):
            out.append(f"{where}: {a!r} != {b!r}")
    elif a != b:
        out.append(f"{where}: {a!r} != {b!r}")


def compare(a: Path, b: Path, rtol: float) -> int:
    diffs: list[str] = []
    for fa in sorted(a.glob("*.json")):
        fb = b / fa.name
        if not fb.is_file():
            diffs.append(f"{fa.name}: missing in B")
            continue
        _diff(json.loads(fa.read_text()), json.loads(fb.read_text()), fa.stem, rtol, diffs)
    for line in diffs:
        print(line)
    print(f"{len(diffs)} difference(s)")
    return 1 if diffs else 0


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--write", type=Path)
    ap.add_argument("--compare", nargs=2, type=Path)
    ap.add_argument("--rtol", type=float, default=1e-9)
    args = ap.parse_args()
    if args.write:
        sys.exit(write(args.write))
    if args.compare:
        sys.exit(compare(*args.compare, args.rtol))
    ap.error("give --write DIR or --compare A B")


if __name__ == "__main__":
    main()
