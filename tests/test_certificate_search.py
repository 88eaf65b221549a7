"""Certificate files of parts the search decides by the pattern certificate (and by
branch and bound): the round trip search -> certificate -> audit, the numbers checked
against independent numpy computations, and the audit's refusals of tampered evidence.
"""

from __future__ import annotations

import copy
import itertools
import json
import math

import numpy as np
import pytest

from retro_lmi import evidence
from retro_lmi.auditor import audit
from retro_lmi.generators import plant_clusters, random_tree_network
from retro_lmi.io import write_system
from retro_lmi.resilience import check_assumption1
from retro_lmi.resilience.patterns import pattern_certificate
from retro_lmi.system import Network
from tests.cli_helpers import invoke


def _abscissa(net: Network, members) -> float:
    return float(np.linalg.eigvals(net.subnetwork(list(members)).A_cl).real.max())


@pytest.fixture(scope="module")
def two_way(tmp_path_factory):
    """Three hard clusters coupled both ways to a tree of 40: one part of 49, decided
    by the pattern certificate."""
    net = plant_clusters(random_tree_network(40, seed=2), 3, one_way=False, seed=2)
    rep = check_assumption1(net, method="search", budget=120)
    cert = evidence.build_certificate(net, rep, margin=0.0, budget=120)
    d = tmp_path_factory.mktemp("pattern")
    sysfile = d / "system.json"
    write_system(sysfile, net)
    return net, rep, cert, sysfile


def _pattern_part(cert):
    (part,) = [p for p in cert["parts"] if p["evidence"]["kind"] == "pattern"]
    return part


# ------------------------------------------------------------------ round trips
def test_pattern_round_trip_two_way(two_way, tmp_path):
    net, rep, cert, sysfile = two_way
    assert rep.verdict == "holds"
    assert [r["by"] for r in rep.decided_by] == ["pattern certificate"]
    assert "evidence" not in rep.to_dict()
    part = _pattern_part(cert)
    ev = part["evidence"]
    assert sorted(c["subsystems"][0] for c in ev["clusters"]) == ["c1_1", "c2_1", "c3_1"]
    assert all(len(c["patterns"]) == 8 for c in ev["clusters"])
    res = audit(sysfile, cert)
    assert res.status == "valid", res.reason
    assert res.exit_code == 0 and res.parts[0]["kind"] == "pattern"
    # the certified margin is the decay of the evidence, at most the report's margin and
    # at most minus the abscissa of any sub-network (numpy, with a rounding slack)
    cm = cert["certified_margin"]
    assert cm == ev["decay"] and 0.0 < cm <= rep.certified_margin
    for members in [range(net.N), *(net.positions([f"c{m}_{k}" for k in (1, 2, 3)])
                                    for m in (1, 2, 3))]:
        assert cm <= -_abscissa(net, members) + 1e-9
    # and through the command line
    cfile = tmp_path / "cert.json"
    cfile.write_text(json.dumps(cert))
    rc, out, err = invoke("audit", str(sysfile), str(cfile))
    assert rc == 0, (out, err)


def _x_of(net: Network, ev: dict, members: list[int], choice: dict[int, tuple]) -> float:
    """Largest eigenvalue (numpy) of ``(A_I + aI)^T P_I + P_I (A_I + aI)`` for the
    sub-network ``I = members``, ``P_I`` assembled from the evidence's blocks for the
    pattern ``I n H_m`` of each cluster: the statement the proof gives, computed here
    without the audit."""
    ids = net.ids
    a = ev["decay"]
    Acl = net.subnetwork(members).A_cl + a * np.eye(sum(net.subsystems[k].n for k in members))
    off = np.cumsum([0] + [net.subsystems[k].n for k in members])
    where = {k: (off[i], off[i + 1]) for i, k in enumerate(members)}
    P = np.zeros_like(Acl)
    inI = set(members)
    for k in members:
        if ids[k] in ev["P_far"]:
            lo, hi = where[k]
            P[lo:hi, lo:hi] = ev["P_far"][ids[k]]
    for m, c in enumerate(ev["clusters"]):
        Hp = choice[m]
        pat = next(p for p in c["patterns"] if set(p["subsystems"]) == set(Hp))
        for j, blk in pat["P"].items():
            k = net.index[j]
            if k in inI:
                lo, hi = where[k]
                P[lo:hi, lo:hi] = blk
        if Hp:
            st = np.concatenate([np.arange(*where[net.index[h]]) for h in Hp])
            P[np.ix_(st, st)] = pat["full"]
    X = Acl.T @ P + P @ Acl
    return float(np.linalg.eigvalsh((X + X.T) / 2)[-1])


def test_pattern_blocks_prove_random_subsets(two_way):
    """The evidence's blocks give a Lyapunov inequality on random sub-networks (numpy)."""
    net, _, cert, _ = two_way
    ev = _pattern_part(cert)["evidence"]
    rng = np.random.default_rng(5)
    order = {i: k for k, i in enumerate(net.ids)}
    for _ in range(40):
        members = sorted(int(x) for x in np.flatnonzero(rng.random(net.N) < 0.5)) or [0]
        choice = {m: tuple(sorted((h for h in c["subsystems"] if net.index[h] in members),
                                  key=order.__getitem__))
                  for m, c in enumerate(ev["clusters"])}
        assert _x_of(net, ev, members, choice) < 0


def test_one_way_round_trip(tmp_path):
    """One-way clusters are parts of their own (enumerated); the tree part is certified.
    The enumerated parts do not start at position 0 (a regression: their enumeration
    ran on the unrelabelled subgraph)."""
    net = plant_clusters(random_tree_network(40, seed=2), 3, one_way=True, seed=2)
    rep = check_assumption1(net, method="search", budget=120)
    cert = evidence.build_certificate(net, rep, margin=0.0, budget=120)
    write_system(tmp_path / "s.json", net)
    kinds = sorted(p["evidence"]["kind"] for p in cert["parts"])
    assert kinds == ["enumeration"] * 3 + ["lyapunov"]
    res = audit(tmp_path / "s.json", cert)
    assert res.status == "valid", res.reason
    for p in cert["parts"]:
        if p["evidence"]["kind"] == "enumeration":
            assert len(p["evidence"]["blocks"]) == 7  # the 7 subsets of a 3-cycle cluster
    assert cert["certified_margin"] <= -_abscissa(net, range(net.N)) + 1e-9


def test_pattern_radius_one(two_way):
    """Near regions with the neighbours (radius 1), written by the same writer."""
    net, _, cert, sysfile = two_way
    cl = [tuple(net.positions([f"c{m}_{k}" for k in (1, 2, 3)])) for m in (1, 2, 3)]
    pc = pattern_certificate(net, range(net.N), cl, decay=0.05, radius=1)
    assert pc.holds and pc.blocks is not None
    ev = dict(pc.blocks, kind="pattern", decay=0.05, members=pc.members,
              clusters=list(pc.clusters), subsystems=list(pc.members))
    doc = copy.deepcopy(cert)
    doc["parts"][0]["evidence"] = evidence._pattern_evidence(net, ev)
    doc["certified_margin"] = 0.05
    assert any(p["P"] for c in doc["parts"][0]["evidence"]["clusters"]
               for p in c["patterns"])  # ring blocks
    res = audit(sysfile, doc)
    assert res.status == "valid", res.reason
    # the same evidence read with radius 0 has other regions: refused
    doc["parts"][0]["evidence"]["radius"] = 0
    assert audit(sysfile, doc).status == "invalid"


# ------------------------------------------------------------------ tampering
def _tampered(cert, change):
    doc = copy.deepcopy(cert)
    change(_pattern_part(doc)["evidence"])
    return doc


@pytest.mark.parametrize("scale", [10.0, -1.0])
def test_changed_interface_matrix_refused(two_way, scale):
    _, _, cert, sysfile = two_way

    def change(ev):
        ev["clusters"][1]["D"] = (np.asarray(ev["clusters"][1]["D"]) * scale).tolist()

    res = audit(sysfile, _tampered(cert, change))
    assert res.status == "invalid" and res.exit_code == 1
    assert "cone" in res.reason and "not negative definite" in res.reason


def test_changed_pattern_block_refused(two_way):
    _, _, cert, sysfile = two_way

    def change(ev):
        pat = ev["clusters"][0]["patterns"][-1]
        pat["full"] = (np.asarray(pat["full"]) * 100.0).tolist()

    res = audit(sysfile, _tampered(cert, change))
    assert res.status == "invalid"
    assert "the cone of pattern {c1_1, c1_2, c1_3}" in res.reason


def test_asymmetric_block_refused(two_way):
    _, _, cert, sysfile = two_way

    def change(ev):
        pat = ev["clusters"][0]["patterns"][-1]
        pat["full"][0][1] = math.nextafter(pat["full"][0][1], math.inf)

    res = audit(sysfile, _tampered(cert, change))
    assert res.status == "invalid" and "not symmetric" in res.reason


def test_missing_pattern_refused(two_way):
    _, _, cert, sysfile = two_way
    res = audit(sysfile, _tampered(cert, lambda ev: ev["clusters"][2]["patterns"].pop(3)))
    assert res.status == "invalid" and "must list all 8 patterns" in res.reason
    # a pattern listed twice in place of another
    doc = _tampered(cert, lambda ev: ev["clusters"][2]["patterns"].__setitem__(
        3, copy.deepcopy(ev["clusters"][2]["patterns"][2])))
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "listed twice" in res.reason


def test_clusters_violating_the_structure_refused(two_way):
    net, _, cert, sysfile = two_way
    # overlapping clusters
    res = audit(sysfile, _tampered(cert, lambda ev: ev["clusters"][1]["subsystems"].append(
        "c1_1")))
    assert res.status == "invalid" and "clusters overlap" in res.reason
    # a cluster grown by a neighbour of another cluster: the near regions are adjacent
    g = net.graph
    link = next(k for k in set(g.predecessors(net.index["c1_1"])) |
                set(g.successors(net.index["c1_1"])) | set(g.predecessors(
                    net.index["c1_2"])) | set(g.predecessors(net.index["c1_3"]))
                if not net.ids[k].startswith("c"))
    res = audit(sysfile, _tampered(cert, lambda ev: ev["clusters"][1]["subsystems"].append(
        net.ids[link])))
    assert res.status == "invalid" and "are adjacent" in res.reason
    # a cluster dropped: its members are far and have no P_far block
    res = audit(sysfile, _tampered(cert, lambda ev: ev["clusters"].pop(0)))
    assert res.status == "invalid" and "P_far" in res.reason
    # a far block claimed for a cluster member
    res = audit(sysfile, _tampered(cert, lambda ev: ev["P_far"].__setitem__(
        "c1_1", [[1.0, 0.0], [0.0, 1.0]])))
    assert res.status == "invalid" and "P_far" in res.reason


def test_decay_and_margin_checked(two_way):
    _, _, cert, sysfile = two_way
    doc = copy.deepcopy(cert)
    doc["margin"] = _pattern_part(doc)["evidence"]["decay"] * 2
    del doc["certified_margin"]
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "< margin" in res.reason
    doc = copy.deepcopy(cert)
    doc["certified_margin"] = _pattern_part(doc)["evidence"]["decay"] * 1.5
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "certified_margin" in res.reason


def test_every_pattern_subset_listed(two_way):
    """The writer lists every subset of every cluster, the empty one included, in the
    part's order, each with blocks exactly symmetric."""
    net, _, cert, _ = two_way
    ev = _pattern_part(cert)["evidence"]
    for c in ev["clusters"]:
        H = c["subsystems"]
        want = {frozenset(s) for h in range(len(H) + 1) for s in itertools.combinations(H, h)}
        assert {frozenset(p["subsystems"]) for p in c["patterns"]} == want
        for p in c["patterns"]:
            full = np.asarray(p["full"])
            if p["subsystems"]:
                assert np.array_equal(full, full.T)
                assert full.shape[0] == sum(net.subsystems[net.index[h]].n
                                            for h in p["subsystems"])


# ------------------------------------------------------------------ branch and bound
def _fail(network, members, clusters=(), *, decay=0.0, eps=1.0, radius=0):
    """Every pattern certificate fails: the branch and bound has to decide."""
    from retro_lmi.resilience.patterns import PatternCertificate

    return PatternCertificate(False, tuple(members), (), decay, math.nan, math.nan, 0,
                              "forced", "", 0.0, "forced to fail")


def _bnb_case(tmp_path, size, start=0):
    """A stable random tree (written and read back: the file's content is the one
    hashed) whose block-diagonal certificate fails, decided by branch and bound."""
    import networkx as nx

    from retro_lmi.generators import random_network
    from retro_lmi.io import read_system
    from retro_lmi.resilience import bounds, check_search, lyapunov_certificate

    for seed in range(start, start + 40):
        net = random_network(nx.random_labeled_tree(size, seed=seed), coupling=0.9,
                             seed=seed)
        if lyapunov_certificate(net).holds:
            continue
        sysfile = tmp_path / f"bnb{size}_{seed}.json"
        write_system(sysfile, net)
        net = read_system(sysfile)
        with pytest.MonkeyPatch.context() as mp:
            mp.setattr(bounds, "pattern_certificate", _fail)
            rep = check_search(net, exact_subsets=1, margin_steps=0, budget=60)
        if rep.verdict == "holds" and rep.decided_by[0]["by"] == "branch and bound":
            cert = evidence.build_certificate(net, rep, margin=0.0, budget=60)
            ev = cert["parts"][0]["evidence"]
            if ev["kind"] == "branch_and_bound" and any("split" in n for n in ev["nodes"]):
                return net, rep, cert, sysfile
    pytest.skip("no network decided by branch and bound among the seeds")


@pytest.fixture(scope="module")
def bnb(tmp_path_factory):
    return _bnb_case(tmp_path_factory.mktemp("bnb"), 16)


def _covers(node, members: frozenset) -> bool:
    return set(node["F"]) <= members <= set(node["S"]) and "leaf" in node


def test_bnb_round_trip(bnb, tmp_path):
    net, rep, cert, sysfile = bnb
    ev = cert["parts"][0]["evidence"]
    leaves = {n["leaf"]["kind"] for n in ev["nodes"] if "leaf" in n}
    assert "lyapunov" in leaves
    res = audit(sysfile, cert)
    assert res.status == "valid", res.reason
    assert res.parts[0]["kind"] == "branch_and_bound"
    assert cert["certified_margin"] == 0.0 == ev["decay"]
    cfile = tmp_path / "cert.json"
    cfile.write_text(json.dumps(cert))
    rc, out, err = invoke("audit", str(sysfile), str(cfile))
    assert rc == 0, (out, err)


def test_bnb_tree_covers_every_sub_network(bnb):
    """Independently of the audit: every strongly connected sub-network (networkx,
    brute force over connected subtrees) is stable (numpy) and lies under a leaf, or is a
    singleton; each Lyapunov leaf's inequality holds in numpy."""
    import networkx as nx

    net, _, cert, _ = bnb
    ev = cert["parts"][0]["evidence"]
    leaves = [n for n in ev["nodes"] if "leaf" in n]
    g = net.graph
    covered = 0
    for size in range(2, net.N + 1):
        for sub in itertools.combinations(range(net.N), size):
            if not nx.is_strongly_connected(g.subgraph(sub)):
                continue
            names = frozenset(net.ids[k] for k in sub)
            assert any(_covers(n, names) for n in leaves), sorted(names)
            assert _abscissa(net, sub) < 0
            covered += 1
            if covered > 3000:
                break
    for n in leaves:
        leaf = n["leaf"]
        if leaf["kind"] != "lyapunov":
            continue
        from scipy.linalg import block_diag

        S = sorted(net.positions(n["S"]))
        off = dict(zip(S, np.cumsum([0] + [net.subsystems[k].n for k in S]), strict=False))
        order = sorted(net.positions(n["F"]) if n["F"] else ()) + [
            k for k in S if net.ids[k] not in n["F"]]
        perm = np.concatenate([off[k] + np.arange(net.subsystems[k].n) for k in order])
        A = net.subnetwork(S).A_cl[np.ix_(perm, perm)] + leaf["decay"] * np.eye(perm.size)
        blocks = ([np.asarray(leaf["full"])] if n["F"] else []) + [
            np.asarray(leaf["P"][net.ids[k]]) for k in order[len(n["F"]):]]
        P = block_diag(*blocks)
        assert np.linalg.eigvalsh(P)[0] > 0
        assert np.linalg.eigvalsh(A.T @ P + P @ A)[-1] < 0


def test_bnb_missing_node_refused(bnb):
    _, _, cert, sysfile = bnb
    nodes = cert["parts"][0]["evidence"]["nodes"]
    for drop in range(len(nodes)):
        doc = copy.deepcopy(cert)
        gone = doc["parts"][0]["evidence"]["nodes"].pop(drop)
        res = audit(sysfile, doc)
        assert res.status == "invalid", (drop, gone)
        assert "has no record" in res.reason


def test_bnb_tampered_nodes_refused(bnb):
    _, _, cert, sysfile = bnb
    nodes = cert["parts"][0]["evidence"]["nodes"]
    k = next(i for i, n in enumerate(nodes) if "split" in n and n["F"])
    doc = copy.deepcopy(cert)
    node = doc["parts"][0]["evidence"]["nodes"][k]
    node["split"] = node["F"][0]  # not in S - F
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "is not a member of S - F" in res.reason
    k = next(i for i, n in enumerate(nodes) if "leaf" in n and n["leaf"]["kind"] == "lyapunov")
    doc = copy.deepcopy(cert)
    leaf = doc["parts"][0]["evidence"]["nodes"][k]["leaf"]
    j = next(iter(leaf["P"]))
    leaf["P"][j] = (np.asarray(leaf["P"][j]) * 1e4).tolist()
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "not negative definite" in res.reason
    doc = copy.deepcopy(cert)
    doc["parts"][0]["evidence"]["nodes"][k]["leaf"]["decay"] = -1.0
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "leaf decay" in res.reason


def test_bnb_enumeration_leaf_checked(tmp_path):
    """A tree with an enumeration leaf and a singleton: a set dropped from the leaf is
    refused."""
    net, _, cert, sysfile = _bnb_case(tmp_path, 16)
    ev = cert["parts"][0]["evidence"]
    k = next((i for i, n in enumerate(ev["nodes"])
              if "leaf" in n and n["leaf"]["kind"] == "enumeration"), None)
    if k is None:
        pytest.skip("no enumeration leaf")
    doc = copy.deepcopy(cert)
    doc["parts"][0]["evidence"]["nodes"][k]["leaf"]["sets"].pop()
    res = audit(sysfile, doc)
    assert res.status == "invalid" and "strongly connected I with F <= I <= S" in res.reason


def test_bnb_with_algebraic_loops_round_trip(tmp_path):
    """Algebraic loops: the branch and bound's certificate leaves are dissipativity
    certificates of their S; the audit checks them on S."""
    import networkx as nx

    from retro_lmi.generators import random_network
    from retro_lmi.io import read_system
    from retro_lmi.resilience import check_search

    net = random_network(nx.random_labeled_tree(14, seed=19), algebraic=0.3, coupling=0.7,
                         seed=19)
    write_system(tmp_path / "s.json", net)
    net = read_system(tmp_path / "s.json")
    assert net.has_algebraic_loops
    rep = check_search(net, exact_subsets=1, margin_steps=0, budget=60)
    if rep.verdict != "holds" or rep.decided_by[0]["by"] != "branch and bound":
        pytest.skip(f"decided otherwise: {rep.decided_by_text}")
    cert = evidence.build_certificate(net, rep, margin=0.0, budget=60)
    ev = cert["parts"][0]["evidence"]
    assert ev["kind"] == "branch_and_bound"
    kinds = {n["leaf"]["kind"] for n in ev["nodes"] if "leaf" in n}
    assert "dissipativity" in kinds and "lyapunov" not in kinds
    res = audit(tmp_path / "s.json", cert)
    assert res.status == "valid", res.reason
    # a dissipativity leaf with a broken coupling multiplier is refused
    k = next(i for i, n in enumerate(ev["nodes"])
             if "leaf" in n and n["leaf"]["kind"] == "dissipativity")
    doc = copy.deepcopy(cert)
    R = doc["parts"][0]["evidence"]["nodes"][k]["leaf"]["R"]
    j = next(iter(R))
    R[j] = (-np.asarray(R[j])).tolist()
    assert audit(tmp_path / "s.json", doc).status == "invalid"


def test_evidence_kept_out_of_checkpoint_and_report(tmp_path):
    """The blocks go to the report's ``evidence`` (positions) only: not to ``to_dict``
    and not to the search's JSON checkpoint."""
    from retro_lmi.resilience import check_search

    net = plant_clusters(random_tree_network(40, seed=2), 3, one_way=False, seed=2)
    ck = tmp_path / "ck.json"
    rep = check_search(net, budget=60, checkpoint=ck)
    assert rep.verdict == "holds"
    text = ck.read_text()
    json.loads(text)
    assert "P_far" not in text and "patterns" not in text
    assert "evidence" not in json.dumps(rep.to_dict(), default=str)
    assert rep.decided_by[0]["by"] == "pattern certificate"
    (ev,) = rep.evidence
    assert ev["kind"] == "pattern" and ev["subsystems"] == list(range(net.N))
