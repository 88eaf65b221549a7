#!/usr/bin/env python
"""Log-log plot of table (d) of ``bench_scale.py``: seconds of the default check
against N, per family, with the plain loop of per-subsystem passivity LMIs.

Usage::

    python benchmarks/bench_scale.py --only d --out scale.json
    python benchmarks/plot_scale.py scale.json docs/pages/img/fig_check_scale.png

Writes the PNG (and a PDF beside it).
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def main(argv: list[str]) -> int:
    """Plot ``argv[0]`` (the JSON of ``bench_scale.py --out``) to ``argv[1]``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    if len(argv) != 2:
        print(__doc__)
        return 2
    rows = json.loads(Path(argv[0]).read_text(encoding="utf-8")).get("d", [])
    fig, ax = plt.subplots(figsize=(6.4, 4.2))
    families = sorted({r["family"] for r in rows})
    for fam in families:
        mine = [r for r in rows if r["family"] == fam and "seconds" in r]
        ok = [r for r in mine if r.get("exit") in (0, 1)]
        pts = sorted((r["N"], r["seconds"]) for r in ok if r["backend"] == "serial")
        if pts:
            line, = ax.loglog(*zip(*pts, strict=True), "o-",
                              label=f"{fam}: retro-lmi check")
            dask = sorted((r["N"], r["seconds"]) for r in ok if r["backend"] != "serial")
            if dask:
                ax.loglog(*zip(*dask, strict=True), "x", ms=8, color=line.get_color(),
                          label=f"{fam}: on a 2-worker Dask LocalCluster")
            bad = sorted((r["N"], r["seconds"]) for r in mine if r not in ok)
            if bad:
                ax.loglog(*zip(*bad, strict=True), "o", mfc="none", ms=9,
                          color=line.get_color(), label=f"{fam}: no answer (budget)")
    plain = sorted((r["N"], r["plain_loop"]["seconds"]) for r in rows
                   if r.get("plain_loop") and r["family"].startswith("passive tree"))
    if plain:
        ax.loglog(*zip(*plain, strict=True), "k--", label="plain loop of passivity LMIs")
    ax.set_xlabel("subsystems N")
    ax.set_ylabel("seconds (fresh process, file read included)")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    out = Path(argv[1])
    fig.savefig(out, dpi=120)
    fig.savefig(out.with_suffix(".pdf"))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
