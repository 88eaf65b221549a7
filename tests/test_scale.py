"""Scale and parallelism: backends, resumable runs, first failure, parallel synthesis.

* The ``serial``, ``processes`` and ``dask`` backends give bit-for-bit identical
  Assumption 1 reports. Small ``chunk=`` values make many chunks run on several
  workers (a module-scoped 2-worker ``distributed.LocalCluster``).
* Interrupted checks resume from their checkpoint: ``retro-lmi check`` killed with
  SIGTERM, and the Python API interrupted by a ``KeyboardInterrupt`` raised from the
  progress callback. Counterexamples found before the interruption are kept.
* ``first_failure`` stops early with a sub-network that numpy confirms unstable.
* Local gain synthesis in parallel, and the batched Riccati route at N = 20,000.
* The CLI's ``--backend`` and ``--scheduler`` options.

Everything is sized for a 2-core machine (the whole module runs in well under a
minute). The networks are built here from seeded generators; the reference for
"unstable" is a spectral abscissa computed with numpy from the raw stacked matrices.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import Any

import networkx as nx
import numpy as np
import pytest
from typer.testing import CliRunner

from retro_lmi.cli import app
from retro_lmi.exceptions import FormatError, InaccurateSolutionWarning
from retro_lmi.generators import (
    fragile_triangle,
    ill_posed_triangle,
    radial_feeder,
    random_network,
)
from retro_lmi.io import write_system
from retro_lmi.observers.designs import local_gains, retrofit_design
from retro_lmi.observers.local import LocalLMISynthesizer, Region
from retro_lmi.resilience import (
    BRUTE_CHUNK,
    CHECKPOINT_FORMAT,
    Assumption1Report,
    check_brute_force,
    check_exact,
)
from retro_lmi.subsets import count_strongly_connected_subsets
from retro_lmi.system import Network, Subsystem

distributed = pytest.importorskip("distributed")

SRC = Path(__file__).resolve().parents[1] / "src"
RESUMED = "resumed from a checkpoint"
STOPPED = "stopped at the first failure"


# ------------------------------------------------------------------------- helpers
def _key(r: Assumption1Report) -> dict[str, Any]:
    """Everything a backend must reproduce exactly (not the wall time or notes)."""
    return {"holds": r.holds, "well_posed": r.well_posed,
            "worst_abscissa": r.worst_abscissa, "worst_subset": r.worst_subset,
            "smallest_unstable": r.smallest_unstable, "n_unstable": r.n_unstable,
            "n_ill_posed": r.n_ill_posed, "ill_posed_subsets": r.ill_posed_subsets,
            "subsets_checked": r.subsets_checked, "subsets_total": r.subsets_total,
            "method": r.method}


def _numpy_abscissa(net: Network, ids: list[str]) -> float:
    """Spectral abscissa of A_cl(I), assembled here from the raw stacked matrices."""
    st = net.stacked
    pos = sorted(net.index[i] for i in ids)
    ix = net.signal_indices(pos, "n")
    iv = net.signal_indices(pos, "p")
    iw = net.signal_indices(pos, "q")
    A = st["A"][np.ix_(ix, ix)]
    L = st["L"][np.ix_(ix, iv)]
    W = st["W"][np.ix_(iw, ix)]
    Z = st["Z"][np.ix_(iw, iv)]
    M = st["M"][np.ix_(iv, iw)]
    phi = np.eye(len(iw)) - Z @ M
    acl = A + L @ M @ np.linalg.solve(phi, W)
    return float(np.linalg.eigvals(acl).real.max())


def _counter() -> tuple[list[int], Any]:
    calls: list[int] = []
    return calls, calls.append


def _with_unstable_pair(net: Network, a: str, b: str, gain: float = 3.0) -> Network:
    """``net`` with the scalar coupling between ``a`` and ``b`` made strong enough that
    ``{a, b}`` is unstable (checked with numpy)."""
    for sign in (1.0, -1.0):
        la, wa = net[a].L[0, 0], net[a].W[0, 0]
        lb, wb = net[b].L[0, 0], net[b].W[0, 0]
        cpl = dict(net.couplings)
        cpl[(a, b)] = [[gain / (la * wb)]]
        cpl[(b, a)] = [[sign * gain / (lb * wa)]]
        out = Network(net.subsystems, cpl, name=net.name + " (unstable pair)")
        if _numpy_abscissa(out, [a, b]) > 0.5:
            return out
    raise AssertionError("could not make the pair unstable")


def _dense(n: int, seed: int, *, unstable_pair: bool = False) -> Network:
    net = random_network(nx.complete_graph(n), order=1, coupling=0.05, seed=seed,
                         name=f"dense N={n} seed={seed}")
    return _with_unstable_pair(net, "s1", "s2") if unstable_pair else net


def _ill_posed_random(n: int, seed: int) -> Network:
    """Scalar subsystems with ``Z_i = 1`` on a random graph: every edge with
    ``M_ij = M_ji = 1`` makes ``{i, j}`` ill-posed (``I - Z M`` singular)."""
    rng = np.random.default_rng(seed)
    g = nx.gnp_random_graph(n, 0.6, seed=seed)
    subs = [Subsystem(f"s{k + 1}", [[-float(rng.uniform(0.5, 1.5))]],
                      [[float(rng.uniform(0.05, 0.3))]], [[1.0]], [[1.0]], Z=[[1.0]])
            for k in range(n)]
    cpl: dict[tuple[str, str], Any] = {}
    for i, j in g.edges():
        m = 1.0 if rng.random() < 0.4 else float(rng.uniform(-0.6, 0.6))
        cpl[(f"s{i + 1}", f"s{j + 1}")] = [[m]]
        cpl[(f"s{j + 1}", f"s{i + 1}")] = [[m]]
    return Network(tuple(subs), cpl, name=f"random ill-posed N={n}")


def _networks() -> dict[str, Network]:
    directed = nx.gnp_random_graph(9, 0.35, seed=4, directed=True)
    return {
        "dense7-holds": _dense(7, 7),
        "dense8-algebraic": random_network(nx.complete_graph(8), order=1, coupling=0.8,
                                           algebraic=1.0, seed=2),
        "dense8-unstable-pair": _dense(8, 8, unstable_pair=True),
        "tree10": random_network(nx.random_labeled_tree(10, seed=3), order=2,
                                 coupling=0.6, seed=3),
        "directed9": random_network(directed, order=[1, 2] * 4 + [1], coupling=0.8,
                                    algebraic=0.7, feedthrough=0.3, seed=4),
        "radial10": radial_feeder(10),
        "fragile3": fragile_triangle(),
        "illposed3": ill_posed_triangle(),
        "illposed-random8": _ill_posed_random(8, 11),
    }


NETS = _networks()


def _chunk(net: Network, method: str) -> int:
    """Small chunks: about 20-60 per run (at least 3 for the triangles)."""
    if method == "brute":
        return max(2, ((1 << net.N) - 1) // 40)
    return max(2, count_strongly_connected_subsets(net.graph) // 20)


@pytest.fixture(scope="module")
def cluster():
    with warnings.catch_warnings():
        # distributed's own start-up chatter (ports, deprecations), nothing of ours
        warnings.filterwarnings("ignore", module=r"distributed(\.|$)")
        warnings.filterwarnings("ignore", category=DeprecationWarning)
        cl = distributed.LocalCluster(n_workers=2, threads_per_worker=1, processes=True,
                                      host="127.0.0.1", dashboard_address=None)
    try:
        yield cl
    finally:
        cl.close()


# ------------------------------------------------------------ backends agree exactly
def test_network_pool_covers_every_outcome():
    reps = {name: check_exact(net) for name, net in NETS.items()}
    assert any(r.holds for r in reps.values())
    assert any(r.n_unstable and r.well_posed for r in reps.values())
    assert reps["illposed-random8"].n_ill_posed > 0
    assert reps["dense8-algebraic"].n_unstable > 0
    assert not reps["directed9"].holds and NETS["directed9"].graph.is_directed()


@pytest.mark.parametrize("method", ["exact", "brute"])
@pytest.mark.parametrize("name", list(NETS))
def test_backends_bit_for_bit(name, method, cluster):
    net = NETS[name]
    func = check_exact if method == "exact" else check_brute_force
    chunk = _chunk(net, method)
    runs = {}
    for label, kw in {"serial": {"backend": "serial"},
                      "processes": {"backend": "processes", "jobs": 2},
                      "dask": {"backend": "dask", "scheduler": cluster.scheduler_address},
                      }.items():
        calls, prog = _counter()
        runs[label] = func(net, chunk=chunk, progress=prog, **kw)
        assert len(calls) >= 3, (label, len(calls))  # several chunks really ran
        assert sum(calls) == runs[label].subsets_checked
    ref = _key(runs["serial"])
    for label in ("processes", "dask"):
        assert _key(runs[label]) == ref, label
    if method == "brute":
        assert runs["serial"].subsets_checked == 2**net.N - 1


def test_dask_tasks_run_on_both_workers(cluster):
    net = NETS["tree10"]
    # an observer client that is not made the default or the current one
    client = distributed.Client(cluster.scheduler_address, set_as_default=False)
    try:
        before = client.run(lambda dask_worker: dask_worker.state.executed_count)
        r = check_brute_force(net, chunk=8, backend="dask",
                              scheduler=cluster.scheduler_address)
        after = client.run(lambda dask_worker: dask_worker.state.executed_count)
    finally:
        client.close()
    assert len(after) == 2
    ran = {w: after[w] - before.get(w, 0) for w in after}
    assert all(v > 0 for v in ran.values()), ran
    assert sum(ran.values()) >= (2**net.N - 1) // 8
    assert _key(r) == _key(check_brute_force(net, chunk=8))


def test_dask_backend_inside_a_current_client_block(cluster, monkeypatch):
    """Inside a user's ``with Client(...)`` block the backend's own client is not the
    current one; its completion tracker must still run on that client's event loop.
    (With ``as_completed()`` on the current client's loop, an earlier parallel.py
    tracked the futures across loops by 0.1 s polling: 128 chunks took 70 s, not 0.8 s.)
    """
    created: list[Any] = []
    trackers: list[Any] = []

    class RecordingClient(distributed.Client):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            created.append(self)

    def recording_as_completed(*args: Any, **kwargs: Any) -> Any:
        ac = real_as_completed(*args, **kwargs)
        trackers.append(ac)
        return ac

    real_as_completed = distributed.as_completed
    net = NETS["dense8-algebraic"]
    ref = check_brute_force(net, chunk=128)
    with distributed.Client(cluster.scheduler_address):
        monkeypatch.setattr(distributed, "Client", RecordingClient)
        monkeypatch.setattr(distributed, "as_completed", recording_as_completed)
        r = check_brute_force(net, chunk=128, backend="dask",
                              scheduler=cluster.scheduler_address)
        monkeypatch.undo()
    assert _key(r) == _key(ref)
    assert len(created) == 1 and len(trackers) == 1
    # the completion tracker must run on the loop of the client that owns the futures
    assert trackers[0].loop is created[0].loop


def test_results_do_not_depend_on_chunk_size():
    """Not only the backend: the chunking itself does not change the report."""
    for name in ("dense8-algebraic", "illposed-random8", "tree10"):
        net = NETS[name]
        for func in (check_exact, check_brute_force):
            reps = [_key(func(net, chunk=c)) for c in (1, 7, 1 << 16)]
            assert reps[0] == reps[1] == reps[2], (name, func.__name__)


def _near_tie_network() -> Network:
    """Ten decoupled scalar subsystems (so ``A_cl(I)`` is diagonal and the abscissa of
    ``I`` is its largest ``a_i``): s1..s8 at ``-1 - 1.5e-9``, s9 at ``-1 - 2e-10`` and
    s10 at ``-1``. Rounded to 9 decimals s9 and s10 tie for the worst (``-1.0``) and
    s1..s8 do not, so the rule picks ``{s9}`` by the lexicographic tie-break. (An
    earlier ``SubsetSummary`` kept only the 8 smallest candidates within 1e-9 of the running
    maximum: with one subsystem per chunk it lost a tied candidate behind s1..s8, and
    the answer depended on the chunk size and, with processes, on the finish order.)"""
    vals = [-1.0 - 1.5e-9] * 8 + [-1.0 - 2e-10, -1.0]
    return Network([Subsystem(f"s{k + 1}", [[v]], [[1.0]], [[1.0]], [[1.0]])
                    for k, v in enumerate(vals)], {}, name="near ties")


def _rule(net: Network) -> list[str]:
    """The documented rule, by brute force: largest abscissa rounded to 9 decimals,
    then fewest members, then lexicographically first (positions)."""
    import itertools

    best = None
    for k in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), k):
            a = round(float(np.linalg.eigvals(net.subnetwork(list(sub)).A_cl).real.max()), 9)
            key = (-a, len(sub), sub)
            if best is None or key < best:
                best = key
    assert best is not None
    return [net.ids[i] for i in best[2]]


def test_worst_subset_with_near_ties_does_not_depend_on_chunking(cluster):
    net = _near_tie_network()
    want = _rule(net)
    assert want == ["s9"]
    for chunk in (1, 2, 3, 4096):
        r = check_exact(net, chunk=chunk)
        assert r.worst_abscissa == -1.0
        assert r.worst_subset == want, chunk
    for chunk in (1, 64, 1 << 16):
        assert check_brute_force(net, chunk=chunk).worst_subset == want, chunk
    for kw in ({"backend": "processes", "jobs": 2},
               {"backend": "dask", "scheduler": cluster.scheduler_address}):
        assert check_exact(net, chunk=1, **kw).worst_subset == want, kw
        assert check_brute_force(net, chunk=16, **kw).worst_subset == want, kw


# ----------------------------------------------------------------- resumable runs
def _cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "retro_lmi.cli", *args]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(SRC) + os.pathsep + env.get("PYTHONPATH", "")
    env.setdefault("OPENBLAS_NUM_THREADS", "1")
    return env


def _read_checkpoint(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _kill_midway(proc: subprocess.Popen, ck: Path, n_chunks: int, deadline: float
                 ) -> dict[str, Any]:
    """SIGTERM ``proc`` once its checkpoint reports some but not all chunks done.

    The check saves its checkpoint when a chunk finishes more than 2 s (wall clock)
    after the previous save, so on a fast machine a short run could finish before the
    first save. The run is therefore throttled with SIGSTOP/SIGCONT once it had 1 s to
    start (then running half of the time): 2 s of wall clock then hold about a second of
    work, a chunk or two, whatever the machine's speed."""
    running = True
    switch = time.monotonic() + 1.0
    try:
        while time.monotonic() < deadline:
            data = _read_checkpoint(ck)
            if data and not data["complete"] and 0 < len(data["done"]) < n_chunks:
                proc.send_signal(signal.SIGTERM)
                return data
            if proc.poll() is not None:
                pytest.fail(f"run finished (rc {proc.returncode}) before it could be "
                            f"interrupted: {proc.stderr.read() if proc.stderr else ''}")
            if time.monotonic() >= switch:
                running = not running
                proc.send_signal(signal.SIGCONT if running else signal.SIGSTOP)
                switch = time.monotonic() + 0.4
            time.sleep(0.01)
        proc.kill()
        pytest.fail("no partial checkpoint appeared in time")
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGCONT)


def test_cli_sigterm_then_resume(tmp_path):
    """``retro-lmi check --method brute --checkpoint``: SIGTERM midway, rerun, and compare
    with an uninterrupted run started at the same time (N = 18: 4 default-size chunks,
    about 5 s per run). Assumption 1 fails, and its smallest counterexample ``{s1, s2}``
    (mask 3) is found in chunk 0: the resumed run does not recompute chunk 0, so it only
    reports ``{s1, s2}`` if the checkpoint kept it."""
    n = 18
    n_chunks = -(-((1 << n) - 1) // BRUTE_CHUNK)
    assert n_chunks >= 4
    sysfile = tmp_path / "dense18.json"
    write_system(sysfile, _dense(n, 19, unstable_pair=True))
    ck = tmp_path / "ck.json"
    # an explicit budget far above the runs' length: what is compared must not depend
    # on how loaded the machine is (the default 60 s can end a run under load)
    common = ("check", str(sysfile), "--method", "brute", "--quiet", "--json",
              "--budget", "1800")
    env = _env()
    pipes: dict[str, Any] = {"stdout": subprocess.PIPE, "stderr": subprocess.PIPE,
                             "text": True, "env": env}
    fresh = subprocess.Popen(_cli(*common), **pipes)
    first = subprocess.Popen(_cli(*common, "--checkpoint", str(ck)), **pipes)
    _kill_midway(first, ck, n_chunks, time.monotonic() + 120)
    _, err = first.communicate(timeout=60)
    assert first.returncode == 128 + signal.SIGTERM, (first.returncode, err)
    data = json.loads(ck.read_text(encoding="utf-8"))  # valid JSON after the kill
    assert data["format"] == CHECKPOINT_FORMAT and data["kind"] == "brute"
    assert data["complete"] is False
    assert 0 < len(data["done"]) < n_chunks
    # chunk c holds the masks [1 + c * BRUTE_CHUNK, 1 + (c + 1) * BRUTE_CHUNK)
    assert data["summary"]["checked"] == sum(
        min(1 << n, 1 + (c + 1) * BRUTE_CHUNK) - (1 + c * BRUTE_CHUNK) for c in data["done"])
    assert 0 in data["done"] and data["summary"]["smallest_unstable"][0] == [0, 1]
    again = subprocess.Popen(_cli(*common, "--checkpoint", str(ck)), **pipes)
    outs = {}
    for label, proc in (("fresh", fresh), ("again", again)):
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 1, (label, err)  # 1: Assumption 1 fails
        outs[label] = json.loads(out)
    a, b = outs["fresh"], outs["again"]
    for field in ("assumption1", "well_posed", "worst_abscissa", "worst_subset",
                  "subsets_checked", "smallest_unstable", "n_unstable", "n_ill_posed",
                  "ill_posed_subsets"):
        assert a[field] == b[field], field
    assert b["subsets_checked"] == (1 << n) - 1
    assert b["smallest_unstable"] == ["s1", "s2"]
    assert any(RESUMED in note for note in b["notes"]), b["notes"]
    assert not any(RESUMED in note for note in a["notes"])
    assert json.loads(ck.read_text(encoding="utf-8"))["complete"] is True


class _Stop:
    """Progress callback raising KeyboardInterrupt after ``k`` chunks."""

    def __init__(self, k: int) -> None:
        self.k, self.calls = k, 0

    def __call__(self, n: int) -> None:
        self.calls += 1
        if self.calls >= self.k:
            raise KeyboardInterrupt


@pytest.mark.parametrize("backend", ["serial", "processes"])
def test_api_keyboard_interrupt_then_resume(tmp_path, backend):
    net = _dense(10, 3, unstable_pair=True)
    chunk = 32
    n_chunks = -(-((1 << net.N) - 1) // chunk)
    ref = check_brute_force(net, chunk=chunk)
    assert ref.smallest_unstable == ["s1", "s2"]
    ck = tmp_path / "ck.json"
    kw = {"backend": backend, "jobs": 2} if backend == "processes" else {}
    with pytest.raises(KeyboardInterrupt):
        check_brute_force(net, chunk=chunk, checkpoint=ck, progress=_Stop(5), **kw)
    data = json.loads(ck.read_text(encoding="utf-8"))
    assert data["complete"] is False
    assert len(data["done"]) == 5 < n_chunks
    if backend == "serial":
        assert sorted(data["done"]) == [0, 1, 2, 3, 4]
        assert data["summary"]["checked"] == 5 * chunk
        assert data["summary"]["smallest_unstable"][0] == [0, 1]
    # resume (in another backend: the checkpoint does not depend on it)
    calls, prog = _counter()
    r = check_brute_force(net, chunk=chunk, checkpoint=ck, progress=prog)
    assert _key(r) == _key(ref)
    assert f"{RESUMED} (5 chunks already done)" in " ".join(r.notes)
    assert calls[0] == data["summary"]["checked"]  # progress starts at the resumed count
    assert sum(calls) == 2**net.N - 1
    assert len(calls) == 1 + n_chunks - 5
    assert json.loads(ck.read_text(encoding="utf-8"))["complete"] is True
    # a completed checkpoint answers again without recomputing anything
    calls, prog = _counter()
    r2 = check_brute_force(net, chunk=chunk, checkpoint=ck, progress=prog)
    assert _key(r2) == _key(ref) and calls == [2**net.N - 1]


def test_api_exact_interrupt_then_resume_on_dask(tmp_path, cluster):
    net = radial_feeder(14)  # holds; 105 connected subsets
    chunk = 6
    ref = check_exact(net, chunk=chunk)
    ck = tmp_path / "exact.json"
    with pytest.raises(KeyboardInterrupt):
        check_exact(net, chunk=chunk, checkpoint=ck, progress=_Stop(4))
    assert len(json.loads(ck.read_text(encoding="utf-8"))["done"]) == 4
    r = check_exact(net, chunk=chunk, checkpoint=ck, backend="dask",
                    scheduler=cluster.scheduler_address)
    assert _key(r) == _key(ref) and r.holds
    assert any(RESUMED in note for note in r.notes)


def test_first_failure_checkpoint_then_full_resume(tmp_path):
    """A run stopped by first_failure resumes to the full answer without the flag."""
    net = NETS["dense8-algebraic"]
    ref = check_brute_force(net, chunk=8)
    ck = tmp_path / "ff.json"
    part = check_brute_force(net, chunk=8, checkpoint=ck, first_failure=True)
    assert not part.holds and part.subsets_checked < ref.subsets_checked
    assert json.loads(ck.read_text(encoding="utf-8"))["complete"] is False
    full = check_brute_force(net, chunk=8, checkpoint=ck)
    assert _key(full) == _key(ref)


def test_checkpoint_of_another_run_is_rejected(tmp_path):
    net = NETS["dense8-algebraic"]
    ck = tmp_path / "ck.json"
    check_brute_force(net, chunk=16, checkpoint=ck)
    other = NETS["dense7-holds"]
    for call in (lambda: check_brute_force(other, chunk=16, checkpoint=ck),
                 lambda: check_brute_force(net, chunk=32, checkpoint=ck),
                 lambda: check_brute_force(net, chunk=16, margin=1e-6, checkpoint=ck),
                 lambda: check_exact(net, chunk=16, checkpoint=ck)):
        with pytest.raises(ValueError, match="belongs to another"):
            call()
    bad = tmp_path / "bad.json"
    bad.write_text("{not json", encoding="utf-8")
    with pytest.raises(ValueError, match="unreadable"):
        check_exact(net, checkpoint=bad)


def test_checkpoint_in_the_earlier_summary_layout(tmp_path):
    """A checkpoint@1 file in the summary layout of an earlier retro_lmi (near-worst
    candidates instead of one worst subset) is rejected, naming why; it
    used to be accepted silently, and the resumed report had a finite worst_abscissa
    with ``worst_subset == []``."""
    net = radial_feeder(8)
    ref = check_exact(net, chunk=4)
    ck = tmp_path / "old.json"
    check_exact(net, chunk=4, checkpoint=ck)
    data = json.loads(ck.read_text(encoding="utf-8"))
    # the summary as the earlier code wrote it: a list of near-worst candidates
    data["summary"]["worst_candidates"] = [data["summary"].pop("worst")]
    ck.write_text(json.dumps(data), encoding="utf-8")
    with pytest.raises(FormatError, match="written by another version"):
        check_exact(net, chunk=4, checkpoint=ck)
    assert ref.verdict == "holds"


def test_cli_rejects_foreign_checkpoint(tmp_path):
    ck = tmp_path / "ck.json"
    runner = CliRunner()
    r1 = runner.invoke(app, ["check", "--example", "fragile3", "--method", "exact",
                             "--checkpoint", str(ck), "--quiet", "--json"])
    assert r1.exit_code == 1 and ck.exists()
    r2 = runner.invoke(app, ["check", "--example", "path6", "--method", "exact",
                             "--checkpoint", str(ck), "--quiet", "--json"])
    assert r2.exit_code == 2
    assert "belongs to another" in r2.output


# ------------------------------------------------------------------ first failure
def _subtree_count(graph: nx.DiGraph) -> int:
    """Connected induced subgraphs of a tree: ``sum_v prod_children (1 + f(child))``."""
    tree = nx.Graph(graph.to_undirected())
    order = list(nx.dfs_preorder_nodes(tree, 0))
    parent = {0: None, **{v: u for u, v in nx.dfs_edges(tree, 0)}}
    f: dict[int, int] = {}
    for v in reversed(order):
        f[v] = 1
        for c in tree[v]:
            if c != parent[v]:
                f[v] *= 1 + f[c]
    return sum(f.values())


def _fragile_tree(n: int, seed: int) -> Network:
    """A random tree (Assumption 1 far out of reach of an exhaustive check: about
    1e10+ subtrees) made fragile by one strongly coupled edge at ``s1``."""
    tree = nx.random_labeled_tree(n, seed=seed)
    net = random_network(tree, order=1, coupling=0.1, seed=seed, name="fragile tree")
    nbr = min(tree[0])
    return _with_unstable_pair(net, "s1", f"s{nbr + 1}")


@pytest.mark.parametrize("backend", ["serial", "processes"])
def test_first_failure_stops_quickly(backend):
    net = _fragile_tree(60, 5)
    kw = {"backend": backend, "jobs": 2} if backend == "processes" else {}
    r = check_exact(net, first_failure=True, chunk=256, **kw)
    assert not r.holds
    # it stopped early: far fewer sub-networks than the tree has (no timing asserted)
    assert r.subsets_checked < 1e5 < 1e9 < _subtree_count(net.graph)
    assert any(STOPPED in note for note in r.notes)
    assert r.smallest_unstable is not None
    assert _numpy_abscissa(net, r.smallest_unstable) >= -1e-9


def test_first_failure_on_small_fragile_networks():
    for net in (fragile_triangle(), NETS["dense8-unstable-pair"], NETS["tree10"],
                NETS["directed9"]):
        full = check_exact(net)
        r = check_exact(net, first_failure=True, chunk=2)
        assert not r.holds and not full.holds
        assert any(STOPPED in note for note in r.notes)
        assert r.subsets_checked <= full.subsets_checked
        if r.smallest_unstable is not None:
            assert _numpy_abscissa(net, r.smallest_unstable) >= -1e-9
        assert check_brute_force(net, first_failure=True, chunk=2).holds is False
    r = check_exact(fragile_triangle(), first_failure=True)
    assert r.smallest_unstable == ["s1", "s2"]
    assert np.isclose(_numpy_abscissa(fragile_triangle(), ["s1", "s2"]), 1.0)


def test_first_failure_on_ill_posed_network():
    r = check_exact(ill_posed_triangle(), first_failure=True, chunk=1)
    assert not r.holds and not r.well_posed and r.n_ill_posed >= 1
    assert any(STOPPED in note for note in r.notes)


@pytest.mark.parametrize("name", ["dense7-holds", "radial10"])
def test_first_failure_on_network_that_holds(name):
    net = NETS[name]
    ref = check_exact(net, chunk=4)
    r = check_exact(net, chunk=4, first_failure=True)
    assert r.holds and _key(r) == _key(ref)
    assert r.notes == ref.notes == []
    rb = check_brute_force(net, chunk=64, first_failure=True)
    assert _key(rb) == _key(check_brute_force(net, chunk=64))


# ------------------------------------------------------------- retrofit synthesis
@pytest.fixture(scope="module")
def lmi_runs(cluster):
    net = random_network(nx.path_graph(200), order=2, coupling=0.2, seed=5)
    with warnings.catch_warnings():
        # inaccurate solver statuses are re-verified by the code (and counted below)
        warnings.simplefilter("ignore", InaccurateSolutionWarning)
        serial = local_gains(net, method="lmi", decay=0.5)
        par = local_gains(net, method="lmi", decay=0.5, jobs=2, chunk_size=50)
        dask = local_gains(net, method="lmi", decay=0.5, jobs=2, chunk_size=50,
                           backend="dask", scheduler=cluster.scheduler_address)
    return net, serial, par, dask


def test_parallel_lmi_gains_equal_serial(lmi_runs):
    """4 chunks of 50 on 2 worker processes, and on the 2 Dask workers: the same gains
    as in this process.

    (With an earlier ``lmi.solve`` that let cvxpy warm-start, the first solve of each
    freshly compiled problem differed from later ones by up to 5e-4, so the first
    subsystem of every chunk came out differently.)"""
    net, serial, par, dask = lmi_runs
    assert list(par) == list(dask) == list(serial) == list(net.ids)
    for sid in net.ids:
        for other in (par, dask):
            np.testing.assert_allclose(other[sid].H, serial[sid].H, rtol=0, atol=1e-12)
            s = net[sid]
            assert np.linalg.eigvals(s.A + other[sid].H @ s.C).real.max() < -0.5
            assert other[sid].method == "lmi" and other[sid].lmi_margin < 0


def test_lmi_synthesizer_first_solve_equals_later_solves():
    """A freshly compiled problem gives the same gain on its first and later solves
    (so results do not depend on which worker solved what before)."""
    net = random_network(nx.path_graph(40), order=2, coupling=0.2, seed=5)
    for sid in ("s1", "s20", "s35"):
        s = net[sid]
        syn = LocalLMISynthesizer(2, 1, Region(decay=0.5))
        first, second, third = (syn.solve(s.A, s.C) for _ in range(3))
        np.testing.assert_array_equal(second.H, third.H)
        np.testing.assert_allclose(first.H, second.H, rtol=0, atol=1e-12)


def test_riccati_route_20000_subsystems():
    n = 20_000
    net = random_network(nx.path_graph(n), order=2, coupling=0.2, seed=20)
    d = retrofit_design(net, method="riccati")
    assert d.n_riccati == n and d.n_lmis == 0 and len(d.gains) == n
    A = np.stack([s.A for s in net.subsystems])
    C = np.stack([s.C for s in net.subsystems])
    H = np.stack([d.gains[s.id] for s in net.subsystems])
    absc = np.linalg.eigvals(A + H @ C).real.max(axis=1)
    assert absc.shape == (n,) and bool(np.all(absc < 0)), absc.max()
    np.testing.assert_allclose(absc, [d.local[s.id].abscissa for s in net.subsystems],
                               rtol=1e-9, atol=1e-12)


def test_riccati_route_in_parallel_equals_serial():
    """4,000 subsystems: 2 chunks of the default 2,000 on 2 worker processes."""
    net = random_network(nx.path_graph(4_000), order=2, coupling=0.2, seed=21)
    serial = retrofit_design(net, method="riccati")
    par = retrofit_design(net, method="riccati", jobs=2)
    assert list(par.gains) == list(serial.gains)
    for sid, H in serial.gains.items():
        np.testing.assert_array_equal(par.gains[sid], H)


# ------------------------------------------------------------------------------ CLI
VERDICT = ("assumption1", "well_posed", "worst_abscissa", "worst_subset",
           "smallest_unstable", "ill_posed_subsets", "n_ill_posed", "n_unstable",
           "subsets_checked", "subsets_total", "method")


def test_cli_dask_backends_match_serial(tmp_path, cluster):
    """``--backend dask --jobs 2`` (its own 2-worker LocalCluster: the API's
    ``backend="dask", jobs=2`` without a scheduler) and ``--scheduler`` (the fixture
    cluster) print the same JSON verdict as the serial run."""
    # 16,383 strongly connected subsets: 4 chunks of the default exact chunk size
    net = _dense(14, 14, unstable_pair=True)
    sysfile = tmp_path / "dense14.json"
    write_system(sysfile, net)
    base = ["check", str(sysfile), "--method", "exact", "--quiet", "--json"]
    runs = {
        "serial": base,
        "dask-local": [*base, "--backend", "dask", "--jobs", "2"],
        "scheduler": [*base, "--scheduler", cluster.scheduler_address],
        "dask-scheduler": [*base, "--backend", "dask", "--scheduler",
                           cluster.scheduler_address],
    }
    runner = CliRunner()
    outs = {}
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", module=r"distributed(\.|$)")
        for k, args in runs.items():
            res = runner.invoke(app, args)
            assert res.exit_code == 1, (k, res.output, res.exception)
            outs[k] = json.loads(res.stdout)
    ref = {f: outs["serial"][f] for f in VERDICT}
    assert ref["assumption1"] is False and ref["smallest_unstable"] == ["s1", "s2"]
    assert ref["subsets_checked"] == 2**14 - 1
    for k, d in outs.items():
        assert {f: d[f] for f in VERDICT} == ref, k
    assert ref == {f: check_exact(net).to_dict()[f] for f in VERDICT}


@pytest.mark.parametrize(("args", "needle"), [
    (["--backend", "bogus"], "--backend"),
    (["--backend", "processes", "--scheduler", "tcp://127.0.0.1:1"], "scheduler"),
    (["--jobs", "0"], "--jobs"),
])
def test_cli_bad_backend_options_exit_2(args, needle):
    r = CliRunner().invoke(app, ["check", "--example", "fragile3", "--quiet", *args])
    assert r.exit_code == 2, r.output
    assert needle in r.output
