"""The certificate-guided search with its parts (and the two top subtrees of a part's
branch and bound) as Dask or process-pool tasks gives the serial answer (issue 21)."""

from __future__ import annotations

import json
import math
import time

import networkx as nx
import numpy as np
import pytest

from retro_lmi.exceptions import InvalidOptionError
from retro_lmi.generators import (
    hard_cluster,
    plant_clusters,
    plant_unstable_pair,
    random_network,
    random_tree_network,
)
from retro_lmi.numerics import DEFAULT_MARGIN, WELL_POSED_RTOL
from retro_lmi.parallel import TaskPool, open_pool
from retro_lmi.resilience import search as search_mod
from retro_lmi.resilience.search import _components, _join_split, _part_job, check_search
from retro_lmi.resilience.search_state import SearchState
from retro_lmi.resilience.summary import SubsetSummary
from retro_lmi.system import Network, Subsystem

pytest.importorskip("distributed")


@pytest.fixture(scope="module")
def scheduler():
    """One in-process cluster of two single-threaded workers for the module (threads:
    quick to start and reliable on CI; the process backends are tested below)."""
    from distributed import LocalCluster

    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False,
                      dashboard_address=None) as cluster:
        yield cluster.scheduler_address


# ------------------------------------------------------------------ networks
def _chain(blocks: list[Network], seed: int, link: float = 0.5) -> Network:
    """The blocks coupled one way (block ``b`` hears block ``b - 1``): one or more
    strongly connected components per block."""
    g = np.random.default_rng(seed)
    subs, cpl = [], {}
    for b, net in enumerate(blocks):
        ren = {s.id: f"b{b}_{s.id}" for s in net.subsystems}
        subs += [Subsystem(ren[s.id], s.A, s.L, s.W, s.C, B=s.B, Z=s.Z, E=s.E, m=s.m)
                 for s in net.subsystems]
        cpl.update({(ren[i], ren[j]): m for (i, j), m in net.couplings.items()})
        if b:
            prev = blocks[b - 1]
            cpl[(ren[net.ids[int(g.integers(net.N))]],
                 f"b{b - 1}_{prev.ids[int(g.integers(prev.N))]}")] = [[link]]
    return Network(tuple(subs), cpl, name=f"chain {seed}")


def _digraph_blocks(s: int, size: tuple[int, int] = (4, 7), p: float = 0.45) -> Network:
    g = np.random.default_rng(s)
    return _chain([random_network(nx.gnp_random_graph(int(g.integers(*size)), p,
                                                      seed=s * 7 + b, directed=True),
                                  coupling=float(g.choice([0.8, 1.1, 1.4])), seed=s * 7 + b)
                   for b in range(3)], seed=s)


#: seeds of :func:`_digraph_blocks` whose quick sets are all stable and one part is not
#: (the bad part is found by a task: its witness is searched in the parent)
_PART_FAILS = (64, 66, 75, 213, 217, 290, 325, 338, 398)


def _case(k: int) -> tuple[Network, dict]:
    """50 seeded networks, each with several parts, holding and failing."""
    fast = {"exact_subsets": 1, "margin_steps": 1}
    if k < 9:       # a part (not a quick set) is unstable
        return _digraph_blocks(_PART_FAILS[k]), fast
    if k < 13:      # directed blocks that hold (exact parts and certificates)
        return _digraph_blocks(k, p=0.3), fast
    if k < 21:      # a tree and one-way hard clusters: pattern certificates
        s = k - 13
        tree = random_tree_network(4 + s % 4, seed=s, coupling=[0.8, 2.0, 4.0][s % 3])
        return plant_clusters(tree, 2 + s % 2, one_way=True, seed=s), {"margin_steps": 2}
    if k < 31:      # hard clusters and a tree; every other one with an unstable pair
        s = k - 21
        blocks = [hard_cluster(seed=s + b) for b in range(2)] + [
            random_tree_network(5, seed=s, coupling=0.9)]
        if s % 2:
            blocks[2] = plant_unstable_pair(blocks[2], seed=s)[0]
        return _chain(blocks, seed=s), fast
    if k < 41:      # strongly coupled trees: certificates and branch and bound
        s = k - 31
        g = np.random.default_rng(s)
        return _chain([random_network(nx.random_labeled_tree(int(g.integers(6, 9)),
                                                             seed=s + b),
                                      coupling=0.9, seed=s + b) for b in range(3)],
                      seed=s), {"exact_subsets": 1, "margin_steps": 0}
    if k < 47:      # directed cycles, some unstable
        s = k - 41
        g = np.random.default_rng(s)
        return _chain([random_network(nx.cycle_graph(int(g.integers(3, 6)),
                                                     create_using=nx.DiGraph),
                                      coupling=float(g.choice([0.8, 1.5])), seed=s + b)
                       for b in range(3)], seed=s), {"exact_subsets": 1}
    # a part of 14 decided by branch and bound whose root is split into two subtrees
    # (tasks), next to hard clusters
    s = k - 47
    big = random_network(nx.random_labeled_tree(14, seed=32), coupling=1.1, seed=32)
    return _chain([hard_cluster(seed=s), big] + [hard_cluster(seed=s + 5)] * (s % 2),
                  seed=s), {"exact_subsets": 1, "margin_steps": s % 2}


def _close(a, b) -> bool:
    if a is None or b is None:
        return a is None and b is None
    return math.isclose(float(a), float(b), rel_tol=1e-9, abs_tol=1e-12)


def _assert_same(a, b, *, strict: bool = True) -> None:
    """Same verdict, witness, decided parts (by, clusters, sets, margins within 1e-9
    relative), open parts and evidence; ``strict``: also the counts and the notes."""
    assert a.verdict == b.verdict
    assert a.witness == b.witness
    assert a.components == b.components
    assert a.open_parts == b.open_parts
    assert _close(a.certified_margin, b.certified_margin)
    ra, rb = a.decided_by, b.decided_by
    assert isinstance(ra, str) == isinstance(rb, str)
    if isinstance(ra, str):
        assert ra == rb
    else:
        assert len(ra) == len(rb)
        for x, y in zip(ra, rb, strict=True):
            assert {k: v for k, v in x.items() if k != "margin"} == \
                {k: v for k, v in y.items() if k != "margin"}
            assert _close(x["margin"], y["margin"])
    assert (a.evidence is None) == (b.evidence is None)
    for x, y in zip(a.evidence or [], b.evidence or [], strict=True):
        assert (x["kind"], x["subsystems"]) == (y["kind"], y["subsystems"])
        if x["kind"] == "branch_and_bound":
            assert list(x["tree"]) == list(y["tree"])   # the same nodes, in order
    if strict:
        assert (a.subsets_checked, a.n_unstable, a.n_ill_posed, a.lmis_solved) == \
            (b.subsets_checked, b.n_unstable, b.n_ill_posed, b.lmis_solved)
        assert a.notes == b.notes
        assert a.worst_abscissa == pytest.approx(b.worst_abscissa, rel=1e-9)


# ------------------------------------------------------------------ the same answer
def test_cases_have_several_parts_holding_and_failing():
    nets = [_case(k)[0] for k in range(50)]
    assert all(len(_components(n)) >= 2 for n in nets)
    assert sum(len(_components(n)) >= 3 for n in nets) >= 40


def test_dask_search_equals_serial_on_50_networks(scheduler):
    verdicts, bys, calls = set(), set(), []
    real = search_mod._join_split

    def spy(*args, **kwargs):
        calls.append(1)
        return real(*args, **kwargs)

    with pytest.MonkeyPatch.context() as mp:   # the workers are threads of this process
        mp.setattr(search_mod, "_join_split", spy)
        for k in range(50):
            net, kw = _case(k)
            serial = check_search(net, **kw)
            dask = check_search(net, backend="dask", scheduler=scheduler, **kw)
            _assert_same(serial, dask)
            verdicts.add(serial.verdict)
            if serial.verdict == "fails" and len(serial.decided_by) > 1:
                bys.add("part fails")
            bys.update(r["by"] for r in serial.decided_by)
    assert verdicts == {"holds", "fails"}
    assert {"part fails", "exact", "lyapunov certificate", "pattern certificate",
            "branch and bound", "witness"} <= bys
    assert calls   # some branch and bound ran as two subtree tasks


def test_progress_on_total_and_checkpoint_as_serial(scheduler, tmp_path):
    for k in (2, 15, 48):
        net, kw = _case(k)
        seen: dict[str, list[int]] = {"serial": [], "dask": []}
        totals: list[int] = []
        reps = {}
        for name, extra in (("serial", {}), ("dask", {"backend": "dask",
                                                       "scheduler": scheduler})):
            ck = tmp_path / f"{k}-{name}.json"
            reps[name] = check_search(net, progress=seen[name].append,
                                      on_total=totals.append, checkpoint=ck, **kw, **extra)
            reps[name + "-ck"] = json.loads(ck.read_text())
        _assert_same(reps["serial"], reps["dask"])
        assert sum(seen["serial"]) == sum(seen["dask"]) > 0
        assert totals[0] == totals[1] == len(_components(net))
        a, b = reps["serial-ck"], reps["dask-ck"]
        assert a["complete"] and b["complete"]
        assert a["parts"] == b["parts"] and a["summary"] == b["summary"]


def test_resume_decided_parts_and_a_part_in_progress(scheduler, tmp_path):
    """A checkpoint with a decided part, a part in progress in ``current`` and one in
    ``partial`` (a parallel run's): the serial and the Dask resumption agree."""
    net, kw = _case(47)
    comps = _components(net)
    assert len(comps) == 2 and max(map(len, comps)) == 14
    full = check_search(net, **kw)
    ck = tmp_path / "full.json"
    check_search(net, checkpoint=ck, **kw)
    data = json.loads(ck.read_text())
    big = max(range(len(comps)), key=lambda i: len(comps[i]))
    # the big part "in progress" at the root of its branch and bound (no whole-part
    # certificate tried then); the other part decided
    root = {"stack": [[[], list(comps[big])]], "memo": [], "margin": None, "sets": 0,
            "hard": [], "clusters": [], "summary": SubsetSummary().to_json(), "part": big}
    del data["parts"][str(big)]
    data["complete"] = False
    reps = []
    for where in ("current", "partial"):
        d = dict(data, current=root if where == "current" else None)
        if where == "partial":
            d["partial"] = {str(big): root}
        for extra in ({}, {"backend": "dask", "scheduler": scheduler}):
            path = tmp_path / f"{where}-{len(extra)}.json"
            path.write_text(json.dumps(d))
            reps.append(check_search(net, checkpoint=path, **kw, **extra))
            after = json.loads(path.read_text())
            assert after["complete"] and after["current"] is None
            assert "partial" not in after
    for r in reps:
        _assert_same(reps[0], r)
        assert r.verdict == full.verdict == "holds"
        assert any("resumed from a checkpoint" in n for n in r.notes)
    assert reps[0].decided_by[big]["by"] == "branch and bound"
    assert reps[0].certified_margin >= full.certified_margin - 1e-12


def test_processes_backend_equals_serial():
    for k in (0, 15, 47):
        net, kw = _case(k)
        _assert_same(check_search(net, **kw),
                     check_search(net, jobs=2, backend="processes", **kw), strict=False)


def test_dask_local_cluster_started_by_the_run():
    net, kw = _case(5)
    _assert_same(check_search(net, **kw), check_search(net, jobs=2, backend="dask", **kw),
                 strict=False)


# ------------------------------------------------------------------ the budget
def test_tiny_budget_leaves_every_part_open(scheduler):
    for k in (13, 47):
        net, kw = _case(k)
        t0 = time.perf_counter()
        r = check_search(net, backend="dask", scheduler=scheduler, budget=0.001, **kw)
        assert time.perf_counter() - t0 < 30   # no hang (generous: a shared machine)
        assert r.verdict == "undecided"
        assert len(r.open_parts) == len(_components(net))
        assert {p["reason"] for p in r.open_parts} == {"budget"}


def test_task_started_after_the_budget_is_open():
    net, kw = _case(47)
    comps = _components(net)
    opts = {"margin": DEFAULT_MARGIN, "rtol": WELL_POSED_RTOL, "margin_steps": 0, "solver": None,
            "exact_subsets": 1, "exact_step": True}
    late = time.time() - 1.0
    saved = {"stage": "hardness", "summary": SubsetSummary().to_json(), "part": 1}
    r = _part_job(net, opts, 1, comps[1], saved, False, ({}, {}), late, None)
    assert r["kind"] == "open" and r["what"] == ("budget", [])
    assert r["current"] is saved and r["lmis"] == 0   # the saved state is kept
    node = [[], list(comps[1])]
    sub = {"stack": [node], "memo": [], "margin": None, "sets": 0, "hard": [],
           "clusters": []}
    r = _part_job(net, opts, 1, comps[1], None, False, ({}, {}), late, sub)
    assert r["kind"] == "open" and r["current"]["stack"] == [node]   # resumable


# ------------------------------------------------------------------ the pieces
def _res(kind, what, *, summary=None, current=None, evidence=None, lmis=1):
    return {"kind": kind, "what": what, "summary": summary or SubsetSummary(checked=1),
            "notes": [kind], "lmis": lmis, "evidence": evidence, "current": current,
            "cache": {}, "screens": {}, "checked": 1}


def _first():
    info = {"root": [[], [0, 1, 2]], "k": 2, "nodes": [[[2], [0, 1, 2]], [[], [0, 1]]],
            "hard": [1], "clusters": [[1, 2]]}
    return _res("split", info)


def _run():
    net = hard_cluster()
    run = search_mod._Search(net, 0.0, None, math.inf, 0, None, 1, None)
    run.part_index = 3
    return run


def _rec(margin, sets):
    return {"subsystems": [], "by": "branch and bound", "clusters": [], "margin": margin,
            "sets": sets}


def test_join_split_takes_the_first_subtree_in_serial_order():
    run, first = _run(), _first()
    tree_a = {((2,), (0, 1, 2)): {"leaf": None}}
    tree_b = {((), (0, 1)): {"sets": [(0,)]}}
    a = _res("holds", _rec(0.5, 3), evidence={"tree": tree_a})
    b = _res("holds", _rec(0.25, 4), evidence={"tree": tree_b})
    out = _join_split(run, (0, 1, 2), first, [a, b])
    assert out["kind"] == "holds" and out["what"]["margin"] == 0.25
    assert out["what"]["sets"] == 7 and out["what"]["clusters"] == [[1, 2]]
    assert list(out["evidence"]["tree"]) == [((), (0, 1, 2)), ((2,), (0, 1, 2)),
                                             ((), (0, 1))]
    assert out["notes"] == ["split", "holds", "holds"] and out["lmis"] == 3
    assert out["summary"].checked == 3
    # the first bad subtree (in the serial order) decides; a later one is not counted
    out = _join_split(run, (0, 1, 2), first, [_res("bad", (2,)), _res("bad", (0, 1))])
    assert out["kind"] == "bad" and out["what"] == (2,) and out["lmis"] == 2
    out = _join_split(run, (0, 1, 2), first, [_res("bad", (2,)), None])
    assert out["kind"] == "bad" and out["what"] == (2,)
    out = _join_split(run, (0, 1, 2), first, [a, _res("bad", (0, 1))])
    assert out["kind"] == "bad" and out["what"] == (0, 1)
    out = _join_split(run, (0, 1, 2), first, [a, _res("undecided", "why")])
    assert out["kind"] == "undecided" and out["what"] == "why"


def test_join_split_open_subtree_gives_a_resumable_state():
    run, first = _run(), _first()
    cur = {"stack": [[[2, 1], [0, 1, 2]]], "memo": [[[2], [0, 1, 2]]], "margin": 0.75,
           "sets": 2}
    a = _res("open", ("budget", [(1, 2)]), current=cur)
    b = _res("holds", _rec(0.25, 4))
    out = _join_split(run, (0, 1, 2), first, [a, b])
    assert out["kind"] == "open" and out["what"] == ("budget", [(1, 2)])
    st = out["current"]
    assert st["stack"] == [[[2, 1], [0, 1, 2]]] and st["part"] == 3
    assert st["memo"] == sorted([[[], [0, 1, 2]], [[2], [0, 1, 2]]])
    assert (st["margin"], st["sets"]) == (0.25, 6)
    assert st["hard"] == [1] and st["clusters"] == [[1, 2]]
    assert st["summary"]["checked"] == 3
    # both open: the first subtree's nodes on top of the stack (popped first)
    b_open = _res("open", ("budget", []), current={"stack": [[[], [0, 1]]], "memo": [],
                                                    "margin": None, "sets": 0})
    st = _join_split(run, (0, 1, 2), first, [a, b_open])["current"]
    assert st["stack"] == [[[], [0, 1]], [[2, 1], [0, 1, 2]]] and st["margin"] == 0.75


def test_search_state_partial_round_trip(tmp_path):
    st = SearchState("fp", {0: {"by": "exact"}}, SubsetSummary(checked=2),
                     {"part": 1, "stack": []}, {2: {"part": 2, "stack": [[[], [3]]]}})
    assert st.in_progress(1)["part"] == 1 and st.in_progress(2)["part"] == 2
    assert st.in_progress(0) is None
    st.save(tmp_path / "c.json")
    back = SearchState.load(tmp_path / "c.json", "fp")
    assert back.partial == st.partial and back.current == st.current
    assert "partial" not in SearchState("fp").to_json(False)   # serial files unchanged


def test_task_pool_serial_and_cancel():
    net = hard_cluster()
    with open_pool(net) as pool:
        assert isinstance(pool, TaskPool) and pool.kind == "serial"
        t1 = pool.submit(_n_subsystems, (1,))
        t2 = pool.submit(_n_subsystems, (2,))
        pool.cancel(t1)
        assert pool.pending == 1
        assert pool.wait_any() == [(t2, 5)]
        assert pool.wait_any() == []


def _n_subsystems(network: Network, extra: int) -> int:
    return network.N + extra


@pytest.mark.parametrize("kw", [{"jobs": 0}, {"backend": "threads"},
                                {"backend": "processes", "scheduler": "tcp://x:1"}])
def test_bad_options_refused(kw):
    with pytest.raises(InvalidOptionError):
        check_search(hard_cluster(), **kw)
