"""Evidence of an Assumption 1 verdict: the system's canonical hash and the certificate
file ``retro-lmi/certificate@1``.

The file format and the rule of the canonical content are specified in
``docs/pages/certificates.md``; :mod:`retro_lmi.auditor` re-checks a certificate without
any of this module (it implements the same hash rule on its own).

What a certificate holds, per verdict
    ``holds``: one part per strongly connected component of the full coupling graph, each
    with the evidence that decided it: the enumerated strongly connected sub-networks
    with their abscissa enclosures (exact and brute routes, the search's exact parts),
    or the Lyapunov blocks ``P_i`` with the decay they prove (block-diagonal Lyapunov
    certificate), or the storage and supply-rate multipliers ``P_i, Q_i, S_i, R_i``
    (dissipativity certificate), or the compositional route's blocks: ``P_i``, the
    bounds ``mu_i``, ``gamma_ij`` and the vector ``d`` (aggregate certificate) or the
    storage and supply rates ``P_i, Q_i, S_i, R_i`` with the local margins ``tau_i``
    (compositional dissipativity certificate), or the blocks of the search's holding pattern
    certificate (far blocks, interface matrices ``D_m`` and one family of blocks per
    pattern of each hard cluster), or the tree of the search's branch and bound (every
    visited node with its split or its leaf: an enumeration or a certificate with its
    blocks). A whole-network certificate is split into its parts:
    the Lyapunov inequality of a part is a principal submatrix of the whole one, and the
    coupling inequality of a part is bounded above by the principal submatrix of the
    whole one (the dropped terms ``M_oC^T Q_o M_oC`` are positive semidefinite).
    ``fails``: the witness alone (an unstable or ill-posed sub-network).
    ``undecided``: nothing is proved; the file records what was decided.

Certified margin of an enumeration
    The blocks of an enumerated part are enclosed against the probe margin of
    :func:`retro_lmi.resilience.margin.enumeration_margin` (the second, tight pass of
    the checker), so that their enclosures prove the certified margin.
"""

from __future__ import annotations

import datetime as _dt
import hashlib
import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from .exceptions import InvalidOptionError
from .numerics import CERTIFIED_MARGIN_RTOL, STABLE
from .resilience.margin import enclosed_blocks, probe_margin
from .system import Network

if TYPE_CHECKING:  # pragma: no cover
    from .resilience.report import Assumption1Report

__all__ = [
    "CERTIFICATE_ENUMERATION_CAP",
    "CERTIFICATE_FORMAT",
    "CERTIFICATE_MAX_BLOCKS",
    "build_certificate",
    "build_verification_certificate",
    "canonical_content",
    "gains_sha256",
    "system_sha256",
    "write_certificate",
]

CERTIFICATE_FORMAT = "retro-lmi/certificate@1"
#: A certificate lists at most this many enumerated blocks (a larger enumeration is not
#: written: the file would be larger than the check is worth re-reading).
CERTIFICATE_MAX_BLOCKS = 2_000_000

#: A part the search decided by a pattern certificate or by branch and bound is written
#: as an enumeration when it has at most this many strongly connected subsets.
CERTIFICATE_ENUMERATION_CAP = 200_000

_MATRICES = ("A", "L", "W", "C", "B", "Z", "U", "E", "D")

Subset = tuple[int, ...]


# ----------------------------------------------------------------------------- hash
def _rows(a: Any) -> list[list[float]]:
    arr = np.asarray(a, dtype=float)
    # + 0.0 turns -0.0 into 0.0 (the canonical content has no negative zero)
    return [[float(x) + 0.0 for x in row] for row in arr]


def canonical_content(network: Network) -> dict[str, Any]:
    """The canonical content of a network (the rule of ``docs/pages/certificates.md``).

    Every one of the nine matrices of each subsystem (zero blocks where absent), as
    lists of rows of floats; the couplings sorted by ``(to, from)``; no name.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> sorted(canonical_content(load_example("path6")))
    ['couplings', 'dt', 'format', 'subsystems']
    """
    subs = []
    for s in network.subsystems:
        item: dict[str, Any] = {"id": s.id}
        for key in _MATRICES:
            item[key] = _rows(getattr(s, key))
        subs.append(item)
    cpl = [{"to": to, "from": frm, "M": _rows(M)}
           for (to, frm), M in sorted(network.couplings.items())]
    return {"format": "retro-lmi/system@1", "dt": getattr(network, "dt", None),
            "subsystems": subs, "couplings": cpl}


def system_sha256(network: Network) -> str:
    """SHA-256 (hex) of the network's canonical content.

    Examples
    --------
    >>> from retro_lmi.io import load_example
    >>> len(system_sha256(load_example("path6")))
    64
    """
    blob = json.dumps(canonical_content(network), sort_keys=True, separators=(",", ":"),
                      ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


# ---------------------------------------------------------------- certificate
def _versions() -> dict[str, str]:
    from importlib import metadata

    out = {"name": "retro_lmi"}
    for dist in ("retro_lmi", "numpy", "scipy", "cvxpy", "clarabel", "python-flint",
                 "networkx"):
        try:
            out["version" if dist == "retro_lmi" else dist] = metadata.version(dist)
        except metadata.PackageNotFoundError:
            out["version" if dist == "retro_lmi" else dist] = "not installed"
    return out


def _parts(network: Network) -> list[Subset]:
    """Strongly connected components of the full coupling graph (sorted positions)."""
    import networkx as nx

    comps = [tuple(sorted(int(x) for x in c))
             for c in nx.strongly_connected_components(network.graph)]
    return sorted(comps, key=lambda c: c[0])


def _part_subsets(network: Network, part: Subset) -> Iterable[Subset]:
    """The strongly connected subsets of ``part`` (network positions; the enumeration
    runs on the part's graph relabelled ``0..len(part)-1``)."""
    import networkx as nx

    from .subsets import strongly_connected_subsets

    local = nx.relabel_nodes(network.graph.subgraph(part), {k: i for i, k in enumerate(part)})
    for c in strongly_connected_subsets(local):
        yield tuple(part[i] for i in c)


def _enumeration_part(network: Network, part: Subset, margin: float, worst: float,
                      deadline: float, budget_left: list[int]) -> dict[str, Any]:
    sets = list(_part_subsets(network, part))
    if len(sets) > budget_left[0]:
        raise InvalidOptionError(
            f"the certificate would list more than {CERTIFICATE_MAX_BLOCKS:,} enumerated "
            "sub-networks; use method='certificate' (a Lyapunov or dissipativity "
            "certificate) for a certificate file of this network")
    budget_left[0] -= len(sets)
    probe = probe_margin(worst, margin)
    blocks = enclosed_blocks(network, sets, probe, deadline)
    if blocks is not None and any(code != STABLE for *_, code in blocks):
        blocks = enclosed_blocks(network, sets, margin, deadline)
    if blocks is None:
        raise TimeoutError("the time budget ran out while the certificate's blocks were "
                           "enclosed")
    ids = network.ids
    rec = []
    for subset, lo, up, code in blocks:
        # a block the float enclosure left open and the exact step decided
        exact = "stable" if code == STABLE and not up < -margin else None
        rec.append({"subsystems": [ids[k] for k in subset],
                    "enclosure": [_num(lo), _num(up)], "exact": exact})
    return {"kind": "enumeration", "blocks": rec}


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _restrict(mats: Sequence[np.ndarray], part: Subset, ids: Sequence[str], *,
              symmetric: bool = True) -> dict[str, list[list[float]]]:
    """The blocks of ``part`` by id; ``symmetric``: written as ``(X + X^T) / 2``, which
    is exactly symmetric in floats (the audit requires exact symmetry)."""
    out = {}
    for k in part:
        m = np.asarray(mats[k], dtype=float)
        out[ids[k]] = _rows((m + m.T) / 2 if symmetric and m.size else m)
    return out


def _witness(network: Network, report: Assumption1Report, margin: float
             ) -> dict[str, Any] | None:
    from .kernels import closed_loop_batches

    pos = {sid: k for k, sid in enumerate(network.ids)}
    if report.ill_posed_subsets:
        names = list(report.ill_posed_subsets[0])
        kind = "ill_posed"
    elif report.smallest_unstable:
        names = list(report.smallest_unstable)
        kind = "unstable"
    elif report.witness:
        names = list(report.witness["subsystems"])
        kind = "unstable" if report.witness.get("abscissa") is not None else "ill_posed"
    else:
        return None
    subset = tuple(sorted(pos[n] for n in names))
    enclosure = None
    for batch in closed_loop_batches(network, [subset]):
        if kind == "unstable" and bool(batch.well_posed[0]):
            bd = batch.bounds(margin)
            enclosure = [_num(float(bd.lower[0])), _num(float(bd.upper[0]))]
    return {"subsystems": [network.ids[k] for k in subset], "kind": kind,
            "enclosure": enclosure}


def build_certificate(network: Network, report: Assumption1Report, *, margin: float,
                      budget: float | None = None) -> dict[str, Any]:
    """The ``retro-lmi/certificate@1`` object of a report.

    Parameters
    ----------
    network : Network
        The network the report is about.
    report : Assumption1Report
        The outcome of :func:`~retro_lmi.resilience.check_assumption1` (with its
        ``evidence`` when a certificate decided).
    margin : float
        The margin the check was run with.
    budget : float, optional
        Seconds for enclosing the enumerated blocks (exact routes).

    Returns
    -------
    dict

    Raises
    ------
    InvalidOptionError
        The enumeration is too large to list (:data:`CERTIFICATE_MAX_BLOCKS`).
    """
    deadline = math.inf if budget is None else time.perf_counter() + budget
    ids = network.ids
    cert: dict[str, Any] = {
        "format": CERTIFICATE_FORMAT,
        "claim": "assumption1",
        "system": {"sha256": system_sha256(network), "name": network.name,
                   "ids": list(ids)},
        "tool": _versions(),
        "created": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "margin": float(margin),
        "verdict": report.verdict,
        "method": report.method,
        "parts": [],
        "witness": None,
    }
    if report.verdict == "fails":
        cert["witness"] = _witness(network, report, margin)
        return cert
    if report.verdict != "holds":
        cert["reason"] = report.reason
        return cert
    evidence = report.evidence or []
    budget_left = [CERTIFICATE_MAX_BLOCKS]
    proved: list[float] = []
    for part in _parts(network):
        ev = _part_evidence(network, part, evidence, report, margin, deadline, budget_left)
        cert["parts"].append({"subsystems": [ids[k] for k in part], "evidence": ev})
        proved.append(_proved(ev))
    if proved and all(math.isfinite(p) for p in proved):
        cert["certified_margin"] = max(min(proved), float(margin))
    return cert


def _proved(ev: Mapping[str, Any]) -> float:
    """The decay a part's evidence proves (``-max upper`` for an enumeration)."""
    if ev["kind"] == "unsupported":
        return math.nan
    if ev["kind"] == "enumeration":
        ups = [b["enclosure"][1] for b in ev["blocks"]]
        if any(u is None for u in ups):
            return math.nan
        return -max(ups) if ups else math.inf
    return float(ev["decay"])


def _part_evidence(network: Network, part: Subset, evidence: list[dict[str, Any]],
                   report: Assumption1Report, margin: float, deadline: float,
                   budget_left: list[int]) -> dict[str, Any]:
    ids = network.ids
    for ev in evidence:
        if ev["kind"] in COMPOSITIONAL_KINDS:
            got = _compositional_evidence(network, part, ev)
            if got is not None:
                return got
            continue
        members = ev.get("subsystems")
        if members is not None and not set(part) <= set(members):
            continue
        if ev["kind"] in ("lyapunov", "stein"):
            return {"kind": ev["kind"], "decay": float(ev["decay"]),
                    "P": _restrict(_per_subsystem(network, ev, "P"), part, ids)}
        if ev["kind"] in ("dissipativity", "discrete_dissipativity"):
            out: dict[str, Any] = {"kind": ev["kind"], "decay": float(ev["decay"])}
            for key in ("P", "Q", "S", "R"):
                out[key] = _restrict(_per_subsystem(network, ev, key), part, ids,
                                     symmetric=key != "S")
            return out
        if ev["kind"] == "pattern" and set(ev["subsystems"]) == set(part):
            return _pattern_evidence(network, ev)
        if ev["kind"] == "branch_and_bound" and set(ev["subsystems"]) == set(part):
            bnb = _bnb_evidence(network, ev)
            if bnb is not None:
                return bnb
        if ev["kind"] == "enumeration":
            break
    if isinstance(report.decided_by, list):
        return _search_part(network, part, report.decided_by, margin, deadline, budget_left)
    worst = report.worst_abscissa if not report.worst_is_bound else math.nan
    return _enumeration_part(network, part, margin, worst, deadline, budget_left)


#: The evidence kinds of the compositional route (continuous and discrete time).
COMPOSITIONAL_KINDS = ("aggregate", "compositional", "discrete_aggregate",
                       "discrete_compositional")


def _compositional_evidence(network: Network, part: Subset, ev: Mapping[str, Any]
                            ) -> dict[str, Any] | None:
    """The ``aggregate`` or ``compositional`` evidence of a part (their ``discrete_``
    kinds in discrete time; docs/pages/certificates.md)
    from the route's record (members by id, blocks as rows); None when it does not cover
    the part.

    An aggregate certificate of a larger set of members holds for the part too (its
    restriction: the dropped terms ``gamma_ij d_j`` of the row test are ``>= 0``); a
    compositional one is written only for exactly its own members (restricting ``H``
    can lose its diagonal dominance)."""
    ids = network.ids
    names = [ids[k] for k in part]
    members = {str(i) for i in ev["subsystems"]}
    aggregate = ev["kind"] in ("aggregate", "discrete_aggregate")
    if not set(names) <= members or (not aggregate and set(names) != members):
        return None
    out: dict[str, Any] = {"kind": ev["kind"], "decay": float(ev["decay"])}
    if aggregate:
        inside = set(names)
        out["P"] = {i: _sym(ev["P"][i]) for i in names}
        # a member without states has mu = -inf; the comparison matrix uses -1 for it
        out["mu"] = {i: float(ev["mu"][i]) if math.isfinite(float(ev["mu"][i])) else -1.0
                     for i in names}
        out["gamma"] = [[str(to), str(frm), float(g)] for to, frm, g in ev["gamma"]
                        if to in inside and frm in inside]
        out["d"] = {i: float(ev["d"][i]) for i in names}
        return out
    for key in ("P", "Q", "S", "R"):
        out[key] = {i: (_rows(np.asarray(ev[key][i], dtype=float)) if key == "S"
                        else _sym(ev[key][i])) for i in names}
    out["tau"] = {i: float(ev["tau"][i]) for i in names}
    return out


def _search_part(network: Network, part: Subset, records: list[dict[str, Any]],
                 margin: float, deadline: float, budget_left: list[int]) -> dict[str, Any]:
    """Evidence of a part the search decided and kept no blocks of (the pattern and
    branch-and-bound evidence the search keeps is written by :func:`_part_evidence`):
    its enumeration, or its whole-part certificate solved again, at the certified margin
    of the part (less 1 %), else at the requested margin."""
    from .resilience.certificates import dissipativity_certificate, lyapunov_certificate

    names = {network.ids[k] for k in part}
    rec = next((r for r in records if names <= set(r["subsystems"])), None)
    by = "" if rec is None else str(rec["by"])
    if by == "exact" or rec is None:
        worst = -float(rec["margin"]) if rec is not None and rec.get("margin") else math.nan
        return _enumeration_part(network, part, margin, worst, deadline, budget_left)
    sub = network.restrict(list(part))
    target = rec.get("margin")
    tries = [float(margin)]
    if target is not None and float(target) > margin:
        tries.insert(0, max(float(margin), (1.0 - CERTIFIED_MARGIN_RTOL) * float(target)))
    local = list(range(len(part)))
    for a in tries:
        if not sub.has_algebraic_loops:
            lc = lyapunov_certificate(sub, decay=a)
            if lc.holds:
                return {"kind": "stein" if sub.is_discrete else "lyapunov", "decay": a,
                        "P": _restrict(lc.P, tuple(local), sub.ids)}
        dc = dissipativity_certificate(sub, decay=a)
        if dc.holds:
            out: dict[str, Any] = {"kind": "discrete_dissipativity" if sub.is_discrete
                                   else "dissipativity", "decay": a}
            for key in ("P", "Q", "S", "R"):
                out[key] = _restrict(getattr(dc, key), tuple(local), sub.ids,
                                     symmetric=key != "S")
            return out
    # no blocks kept (a part decided before a resumed run, a substituted pattern
    # certificate): a part with few enough strongly connected subsets is enumerated
    from itertools import islice

    cap = min(CERTIFICATE_ENUMERATION_CAP, budget_left[0])
    count = sum(1 for _ in islice(_part_subsets(network, part), cap + 1))
    if count <= cap:
        return _enumeration_part(network, part, margin, math.nan, deadline, budget_left)
    return {"kind": "unsupported", "by": by,
            "reason": f"the part was decided by the search's {by}, whose evidence is not "
                      "written to certificate files yet; no whole-part certificate holds "
                      f"and it has more than {cap:,} strongly connected sub-networks to "
                      "enumerate"}


def _sym(x: Any) -> list[list[float]]:
    """``(X + X^T) / 2`` as rows (exactly symmetric in floats); ``[]`` for None."""
    if x is None:
        return []
    m = np.asarray(x, dtype=float)
    return _rows((m + m.T) / 2) if m.size else []


def _pattern_evidence(network: Network, ev: Mapping[str, Any]) -> dict[str, Any]:
    """The ``pattern`` evidence of a part (docs/pages/certificates.md) from the blocks
    of the search's holding pattern certificate (positions and arrays)."""
    from itertools import combinations

    ids = network.ids
    by_pattern = {(int(m), tuple(int(k) for k in Hp)): (ring, full)
                  for m, Hp, ring, full in ev["patterns"]}
    clusters = []
    for m, H in enumerate(ev["clusters"]):
        pats = []
        for h in range(len(H) + 1):
            for Hp in combinations(tuple(int(k) for k in H), h):
                ring, full = by_pattern.get((m, Hp), ({}, None))  # no cone: no blocks
                pats.append({"subsystems": [ids[k] for k in Hp],
                             "P": {ids[int(j)]: _sym(P) for j, P in ring.items()},
                             "full": _sym(full)})
        clusters.append({"subsystems": [ids[int(k)] for k in H], "D": _sym(ev["D"][m]),
                         "patterns": pats})
    return {"kind": "pattern", "decay": float(ev["decay"]), "radius": int(ev["radius"]),
            "P_far": {ids[int(f)]: _sym(ev["P_far"][f]) for f in ev["far"]},
            "clusters": clusters}


def _leaf_evidence(network: Network, ev: Mapping[str, Any] | None
                   ) -> dict[str, Any] | None:
    """A certificate leaf of the branch and bound (None: no blocks were kept)."""
    ids = network.ids
    if ev is None:
        return None
    if ev["kind"] == "pattern":
        return _pattern_evidence(network, ev)
    if ev["kind"] == "lyapunov":
        full, order, blocks = ev["full"], ev["order"], ev["blocks"]
        rest = order[len(full):]
        return {"kind": "lyapunov", "decay": float(ev["decay"]),
                "full": _sym(blocks[0]) if full else [],
                "P": {ids[int(k)]: _sym(b) for k, b in
                      zip(rest, blocks[1 if full else 0:], strict=True)}}
    if ev["kind"] == "dissipativity":
        out: dict[str, Any] = {"kind": "dissipativity", "decay": float(ev["decay"])}
        for key in ("P", "Q", "S", "R"):
            out[key] = {ids[int(k)]: (_rows(np.asarray(b, dtype=float)) if key == "S"
                                      else _sym(b))
                        for k, b in zip(ev["members"], ev[key], strict=True)}
        return out
    return None


def _bnb_evidence(network: Network, ev: Mapping[str, Any]) -> dict[str, Any] | None:
    """The ``branch_and_bound`` evidence of a part (docs/pages/certificates.md): every
    visited node ``(F, S)`` with its split subsystem or its leaf; None when a leaf kept
    no blocks."""
    ids = network.ids
    nodes = []
    for (F, S), rec in ev["tree"].items():
        node: dict[str, Any] = {"F": [ids[k] for k in sorted(F)],
                                "S": [ids[k] for k in sorted(S)]}
        if "split" in rec:
            node["split"] = ids[int(rec["split"])]
        elif "sets" in rec:
            node["leaf"] = {"kind": "enumeration",
                            "sets": [[ids[k] for k in c] for c in rec["sets"]]}
        else:
            leaf = _leaf_evidence(network, rec["leaf"])
            if leaf is None:
                return None
            node["leaf"] = leaf
        nodes.append(node)
    return {"kind": "branch_and_bound", "decay": float(ev["decay"]), "nodes": nodes}


def _per_subsystem(network: Network, ev: Mapping[str, Any], key: str) -> list[np.ndarray]:
    """The evidence's blocks of ``key`` indexed by network position."""
    mats = list(ev[key])
    members = ev.get("subsystems")
    if members is None:
        return [np.asarray(m, dtype=float) for m in mats]
    out: list[np.ndarray] = [np.zeros((0, 0))] * network.N
    for k, m in zip(members, mats, strict=True):
        out[int(k)] = np.asarray(m, dtype=float)
    return out


def write_certificate(path: str | os.PathLike[str], network: Network,
                      report: Assumption1Report, *, margin: float,
                      budget: float | None = None) -> Path:
    """Write the certificate of a report (atomically) and return its path.

    Parameters
    ----------
    path : path-like
    network : Network
    report : Assumption1Report
    margin : float
        The margin the check was run with.
    budget : float, optional
        Seconds for enclosing enumerated blocks.

    Returns
    -------
    Path

    Examples
    --------
    >>> import tempfile, pathlib, json
    >>> import retro_lmi as rl
    >>> net = rl.load_example("path6")
    >>> p = pathlib.Path(tempfile.mkdtemp()) / "cert.json"
    >>> _ = write_certificate(p, net, rl.check(net), margin=0.0)
    >>> json.loads(p.read_text())["verdict"]
    'holds'
    """
    from .io import write_json_atomic

    return write_json_atomic(path, build_certificate(network, report, margin=margin,
                                                     budget=budget))


def gains_sha256(gains: Mapping[str, Any]) -> str:
    """SHA-256 (hex) of gains ``{id: H_i}`` (the rule of ``docs/pages/certificates.md``).

    Examples
    --------
    >>> len(gains_sha256({"a": [[1.0]]}))
    64
    """
    blob = json.dumps({"gains": {k: _rows(v) for k, v in gains.items()}}, sort_keys=True,
                      separators=(",", ":"), ensure_ascii=True, allow_nan=False)
    return hashlib.sha256(blob.encode("utf-8")).hexdigest()


def build_verification_certificate(network: Network, gains: Mapping[str, Any], *,
                                   margin: float = 0.0, budget: float | None = 60.0
                                   ) -> dict[str, Any]:
    """The ``retrofit_verification`` certificate of gains ``H_i`` (eq. 6 observer).

    By the retrofit spectrum theorem the error of eq. 6 on ``Sigma_I`` has the spectrum
    ``spec A_cl(I) u U_{i in I} spec(A_i + H_i C_i)``: the claim is Assumption 1 (with
    its evidence, :func:`build_certificate`) plus every local block stable.

    Parameters
    ----------
    network : Network
    gains : mapping
        ``{id: H_i}``.
    margin : float
        Stable means abscissa ``< -margin``.
    budget : float, optional
        Seconds for the Assumption 1 check and its evidence.

    Returns
    -------
    dict
    """
    from .exact import exact_stability, fmpq_matrix, within_budget
    from .kernels import bounds_where
    from .resilience import check_assumption1

    t0 = time.perf_counter()
    report = check_assumption1(network, margin=margin, budget=budget)
    left = None if budget is None else max(budget - (time.perf_counter() - t0), 1e-3)
    cert = build_certificate(network, report, margin=margin, budget=left)
    cert["claim"] = "retrofit_verification"
    H = {s.id: np.asarray(gains[s.id], dtype=float) for s in network.subsystems}
    cert["gains"] = {k: _rows(v) for k, v in H.items()}
    cert["gains_sha256"] = gains_sha256(H)
    local: list[dict[str, Any]] = []
    bad: str | None = None
    undecided = False
    for s in network.subsystems:
        m = s.A + H[s.id] @ s.C
        bd = bounds_where(m[None], np.ones(1, dtype=bool), None, margin,
                          discrete=network.is_discrete)
        code = int(bd.classify(margin)[0])
        if code == 0 and within_budget(s.n):
            # the exact step on the block the audit forms: A_i + H_i C_i in rationals
            # from the stored floats (an eigenvalue on the boundary is unstable)
            exact = fmpq_matrix(s.A) + fmpq_matrix(H[s.id]) * fmpq_matrix(s.C)
            code = exact_stability(exact, margin, discrete=network.is_discrete)
        local.append({"subsystems": [s.id], "enclosure": [_num(float(bd.lower[0])),
                                                          _num(float(bd.upper[0]))]})
        if code == -1 and bad is None:
            bad = s.id
        undecided = undecided or code == 0
    cert["local"] = local
    if cert["verdict"] == "fails":
        return cert
    if bad is not None:
        cert.update(verdict="fails", parts=[], witness={
            "subsystems": [bad], "kind": "local_unstable",
            "enclosure": next(e["enclosure"] for e in local if e["subsystems"] == [bad])})
        cert.pop("certified_margin", None)
    elif undecided and cert["verdict"] == "holds":
        cert.update(verdict="undecided", reason="a local block A_i + H_i C_i could not be "
                    "decided")
    elif cert["verdict"] == "holds":
        ups = [e["enclosure"][1] for e in local]
        if "certified_margin" in cert and all(u is not None for u in ups):
            cert["certified_margin"] = max(min(cert["certified_margin"], -max(ups)),
                                           float(margin))
    return cert
