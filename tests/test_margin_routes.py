"""One meaning of ``margin`` on every route, certified margins that mean something, and
options a route cannot honour refused (issue 20, items 1 and 6).

The reference numbers are computed here independently: the spectral abscissa of every
sub-network of a network without algebraic loops is the largest real eigenvalue part
of a principal submatrix of ``A + L M W``, enumerated over all ``2^N - 1`` subsets with
``numpy.linalg.eigvals`` (the test networks are symmetric, so normal enough for plain
eigenvalues), and the passive networks have a decay rate known in closed form.
"""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest

from retro_lmi.exceptions import FormatError, InvalidOptionError
from retro_lmi.io import load_example, write_system
from retro_lmi.resilience import check_assumption1
from retro_lmi.system import Network, Subsystem
from tests.cli_helpers import assert_bad_input, invoke

METHODS = ("auto", "exact", "brute", "certificate", "search")


def _brute_worst(net: Network) -> float:
    """The largest abscissa over all sub-networks, by literal enumeration (Z = 0)."""
    st = net.stacked
    acl = st["A"] + st["L"] @ st["M"] @ st["W"]
    off = net.offsets["n"]
    worst = -np.inf
    for r in range(1, net.N + 1):
        for sub in itertools.combinations(range(net.N), r):
            idx = np.concatenate([np.arange(off[k], off[k + 1]) for k in sub])
            worst = max(worst, float(np.linalg.eigvals(acl[np.ix_(idx, idx)]).real.max()))
    return worst


@pytest.fixture(scope="module")
def path6() -> Network:
    return load_example("path6")


@pytest.mark.parametrize("method", METHODS)
def test_path6_fails_with_margin_100_on_every_route(path6, method):
    r = check_assumption1(path6, method=method, margin=100.0)
    assert r.verdict == "fails", (method, r.verdict, r.decided_by_text)
    assert r.certified_margin is None


@pytest.mark.parametrize("method", METHODS)
def test_path6_holds_with_margin_half_on_every_route(path6, method):
    worst = _brute_worst(path6)
    assert worst < -0.5  # the reference: every sub-network decays faster than 0.5
    r = check_assumption1(path6, method=method, margin=0.5)
    assert r.verdict == "holds", (method, r.verdict, r.reason)
    # the certified margin is proved: at least the margin asked for, never more than
    # the true decay of the worst sub-network
    assert r.certified_margin is not None
    assert 0.5 <= r.certified_margin <= -worst + 1e-9


@pytest.mark.parametrize("method", ["exact", "brute", "auto", "search"])
def test_enumeration_certified_margin_within_one_percent(path6, method):
    worst = _brute_worst(path6)
    r = check_assumption1(path6, method=method)
    assert r.verdict == "holds"
    assert 0.99 * -worst <= r.certified_margin <= -worst + 1e-9


def _passive(N: int, *, decay: float, Z: float = 0.0, seed: int = 0) -> Network:
    """Strictly passive subsystems with a lossless (skew) interconnection.

    ``A_i = -decay I + S_i`` (S_i skew), ``L_i = W_i^T``, ``M_ij = -M_ji^T``: with
    ``Z = 0`` the symmetric part of ``A_cl(I)`` is exactly ``-decay I`` for every ``I``,
    so every sub-network has abscissa ``<= -decay``, and the scalar subsystems' own
    abscissa is ``-decay``: the true worst decay is exactly ``decay``. With ``Z_i = z I``
    (z > 0) ``V = |x|^2`` still gives ``dV/dt <= -2 decay |x|^2 - 2 z |v|^2``.
    """
    g = np.random.default_rng(seed)
    subs = []
    for k in range(N):
        s = g.normal(size=(2, 2))
        A = -decay * np.eye(2) + (s - s.T) / 2
        W = g.normal(size=(1, 2))
        subs.append(Subsystem(f"p{k}", A, W.T, W, [[1.0, 0.0]],
                              Z=[[Z]] if Z else None))
    cpl = {}
    for k in range(N - 1):
        c = float(g.uniform(0.5, 1.5))
        cpl[(f"p{k + 1}", f"p{k}")] = [[c]]
        cpl[(f"p{k}", f"p{k + 1}")] = [[-c]]
    return Network(subs, cpl)


def test_passive_network_lyapunov_certificate_proves_its_decay():
    net = _passive(8, decay=0.2)
    assert abs(_brute_worst(net) + 0.2) < 1e-9
    r = check_assumption1(net, method="certificate")
    assert r.decided_by == "block-diagonal Lyapunov certificate"
    assert 0.99 * 0.2 - 1e-9 <= r.certified_margin <= -_brute_worst(net) + 1e-9
    assert check_assumption1(net, method="certificate", margin=0.19).verdict == "holds"
    assert check_assumption1(net, method="certificate", margin=0.5).verdict == "fails"


def test_passive_network_with_algebraic_loops_dissipativity_proves_its_decay():
    net = _passive(6, decay=0.2, Z=0.1)
    assert net.has_algebraic_loops
    r = check_assumption1(net, method="certificate")
    assert r.decided_by == "dissipativity certificate"
    # V = sum |x_i|^2 proves 0.2; the bisection finds at least 99 % of it
    assert 0.99 * 0.2 - 1e-9 <= r.certified_margin
    exact = check_assumption1(net, method="exact")
    assert r.certified_margin <= exact.certified_margin / 0.99 + 1e-9
    assert check_assumption1(net, method="certificate", margin=0.19).verdict == "holds"


def test_search_honours_parallel_options(path6):
    """method='search' runs its parts on a process pool with jobs/backend (issue 21):
    the same answer as the serial search."""
    serial = check_assumption1(path6, method="search")
    pooled = check_assumption1(path6, method="search", jobs=2, backend="processes")
    assert (pooled.verdict, pooled.certified_margin, pooled.decided_by) == (
        serial.verdict, serial.certified_margin, serial.decided_by)
    with pytest.raises(InvalidOptionError, match="scheduler"):
        check_assumption1(path6, method="search", backend="processes",
                          scheduler="tcp://127.0.0.1:1")


def test_max_subsets_only_for_auto(path6):
    with pytest.raises(InvalidOptionError, match="max_subsets"):
        check_assumption1(path6, method="exact", max_subsets=10)


def test_cli_search_takes_the_parallel_options():
    """--method search with --jobs 2 --backend processes: the serial answer."""
    rc, out, err = invoke("check", "--example", "path6", "--method", "search", "--json")
    rc2, out2, err2 = invoke("check", "--example", "path6", "--method", "search",
                             "--backend", "processes", "--jobs", "2", "--json")
    assert rc == rc2 == 0, (err, err2)
    a, b = json.loads(out), json.loads(out2)
    assert (a["verdict"], a["certified_margin"]) == (b["verdict"], b["certified_margin"])


def test_checkpoint_of_another_system_refused_under_auto(tmp_path, path6):
    ck = tmp_path / "ck.json"
    other = load_example("algebraic_ring3")
    r = check_assumption1(other, method="exact", checkpoint=ck)
    assert r.verdict == "holds" and ck.exists()
    # auto decides path6 by its quick tests or the exact check; the foreign checkpoint
    # must not be ignored silently
    with pytest.raises(FormatError, match="another system"):
        check_assumption1(path6, method="auto", checkpoint=ck)
    sysfile = tmp_path / "path6.json"
    write_system(sysfile, path6)
    rc, out, err = invoke("check", sysfile, "--checkpoint", ck, "--quiet")
    assert "another system" in assert_bad_input(rc, out, err)
    # the same system's own checkpoint is accepted
    assert check_assumption1(other, method="auto", checkpoint=ck).verdict == "holds"
    assert json.loads(ck.read_text())["format"] == "retro-lmi/checkpoint@1"


def test_auto_decides_an_unstable_singleton_before_enclosing_large_components(monkeypatch):
    """Issue 21's network of 3,000 with one unstable subsystem spent minutes on the dense
    enclosure of the whole tree (one strongly connected component) before the singleton
    that decides it. The quick tests now run singletons and pairs first: no block larger
    than a pair is enclosed when one of them is bad."""
    from retro_lmi import kernels
    from retro_lmi.generators import random_tree_network

    tree = random_tree_network(60, seed=4)
    subs = list(tree.subsystems)
    bad = subs[17]
    subs[17] = Subsystem(bad.id, bad.A + 5.0 * np.eye(bad.n), bad.L, bad.W, bad.C, B=bad.B)
    net = Network(tuple(subs), tree.couplings)
    # the reference: the subsystem alone is unstable (its own A)
    assert np.linalg.eigvals(subs[17].A).real.max() > 0
    sizes: list[int] = []
    real = kernels.bounds_where

    def spy(stack, ok, scale, margin, **kw):
        sizes.append(int(stack.shape[-1]) if stack.ndim == 3 else 0)
        return real(stack, ok, scale, margin, **kw)

    monkeypatch.setattr(kernels, "bounds_where", spy)
    r = check_assumption1(net, method="auto")
    assert r.verdict == "fails" and r.smallest_unstable == [bad.id]
    assert sizes and max(sizes) <= 2 * 2, sizes
