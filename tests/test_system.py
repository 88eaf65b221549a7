"""Tests for :mod:`retro_lmi.system` (and the batched gather of :mod:`retro_lmi.kernels`).

Every closed-loop quantity is checked against an independent computation done here: the
full interconnection is assembled by hand and solved as one stacked linear system
``[[I, -Z], [-M, I]] [w; v] = [W x + U r; 0]``, column by column, instead of the
``(I - Z M)^{-1}`` formula used by the code under test.
"""

from __future__ import annotations

import itertools
import re

import control
import networkx as nx
import numpy as np
import pytest
from scipy.linalg import block_diag

from retro_lmi.exceptions import DimensionError, IllPosedError
from retro_lmi.generators import ill_posed_triangle, random_network
from retro_lmi.kernels import closed_loop_batches
from retro_lmi.subsets import all_subsets
from retro_lmi.system import WELL_POSED_RTOL, Network, Subsystem

RTOL = 1e-9
ATOL = 1e-11


@pytest.fixture
def rng() -> np.random.Generator:
    return np.random.default_rng(20240611)


# ------------------------------------------------------------------------------ helpers
# Base sizes, all different so that a message can only name the right one.
N_, P_, Q_, L_, M_ = 2, 3, 4, 5, 6


def _base_mats(rng: np.random.Generator) -> dict[str, np.ndarray]:
    shapes = {"A": (N_, N_), "L": (N_, P_), "W": (Q_, N_), "C": (L_, N_),
              "B": (N_, M_), "Z": (Q_, P_), "U": (Q_, M_), "E": (L_, P_), "D": (L_, M_)}
    return {k: rng.standard_normal(s) for k, s in shapes.items()}


def _shape_msg(sid: str, name: str, expected: tuple[int, ...], found: tuple[int, ...]) -> str:
    return (rf"'{re.escape(sid)}'.*\b{name}\b.*{re.escape(str(expected))}"
            rf".*{re.escape(str(found))}")


def _offsets(sizes: list[int]) -> np.ndarray:
    return np.concatenate([[0], np.cumsum(sizes)]).astype(int)


def _hand_stack(net: Network, pos: list[int]) -> dict[str, np.ndarray]:
    """Stacked blocks over the subsystems at ``pos`` (sorted), assembled by hand."""
    subs = [net.subsystems[k] for k in pos]
    out = {k: block_diag(*[getattr(s, k) for s in subs]) for k in "ALWCBZUED"}
    # block_diag of k x 0 blocks: make the shapes explicit
    n = sum(s.A.shape[0] for s in subs)
    p = sum(s.L.shape[1] for s in subs)
    q = sum(s.W.shape[0] for s in subs)
    ll = sum(s.C.shape[0] for s in subs)
    m = sum(s.B.shape[1] for s in subs)
    expect = {"A": (n, n), "L": (n, p), "W": (q, n), "C": (ll, n), "B": (n, m),
              "Z": (q, p), "U": (q, m), "E": (ll, p), "D": (ll, m)}
    for k, shp in expect.items():
        out[k] = np.asarray(out[k]).reshape(shp)
    po = _offsets([s.L.shape[1] for s in subs])
    qo = _offsets([s.W.shape[0] for s in subs])
    M = np.zeros((p, q))
    for a, sa in enumerate(subs):
        for b, sb in enumerate(subs):
            if (sa.id, sb.id) in net.couplings:
                M[po[a]:po[a + 1], qo[b]:qo[b + 1]] = net.couplings[(sa.id, sb.id)]
    out["M"] = M
    return out


def _hand_closed_loop(net: Network, pos: list[int]) -> dict[str, np.ndarray]:
    """A_cl, B_cl, C_cl, D_cl, Gx, Gr of Sigma_I by solving the stacked interconnection."""
    st = _hand_stack(net, pos)
    A, L, W, C, B, Z, U, E, D, M = (st[k] for k in "ALWCBZUEDM")
    n, m = A.shape[0], B.shape[1]
    q, p = Z.shape
    K = np.block([[np.eye(q), -Z], [-M, np.eye(p)]])
    out = {"A_cl": np.zeros((n, n)), "C_cl": np.zeros((C.shape[0], n)),
           "B_cl": np.zeros((n, m)), "D_cl": np.zeros((C.shape[0], m)),
           "Gx": np.zeros((q, n)), "Gr": np.zeros((q, m))}
    for k in range(n):
        x = np.zeros(n)
        x[k] = 1.0
        sol = np.linalg.solve(K, np.concatenate([W @ x, np.zeros(p)]))
        w, v = sol[:q], sol[q:]
        out["A_cl"][:, k] = A @ x + L @ v
        out["C_cl"][:, k] = C @ x + E @ v
        out["Gx"][:, k] = w
    for k in range(m):
        r = np.zeros(m)
        r[k] = 1.0
        sol = np.linalg.solve(K, np.concatenate([U @ r, np.zeros(p)]))
        w, v = sol[:q], sol[q:]
        out["B_cl"][:, k] = B @ r + L @ v
        out["D_cl"][:, k] = D @ r + E @ v
        out["Gr"][:, k] = w
    out["phi"] = np.eye(q) - Z @ M
    out["K"] = K
    return out


def _full_random_network(rng: np.random.Generator, graph: nx.DiGraph, orders: list[int],
                         p: int = 2, q: int = 2, ll: int = 2, m: int = 2,
                         self_loops: bool = False) -> Network:
    """A network with all nine matrices random (U and D nonzero too)."""
    subs = []
    for k, n in enumerate(orders):
        subs.append(Subsystem(
            f"x{k}", A=rng.standard_normal((n, n)) - 2 * np.eye(n),
            L=rng.standard_normal((n, p)), W=rng.standard_normal((q, n)),
            C=rng.standard_normal((ll, n)), B=rng.standard_normal((n, m)),
            Z=0.3 * rng.standard_normal((q, p)), U=rng.standard_normal((q, m)),
            E=rng.standard_normal((ll, p)), D=rng.standard_normal((ll, m))))
    cpl = {}
    for j, i in graph.edges():
        cpl[(f"x{i}", f"x{j}")] = 0.4 * rng.standard_normal((p, q))
    if self_loops:
        for k in range(len(orders)):
            cpl[(f"x{k}", f"x{k}")] = 0.3 * rng.standard_normal((p, q))
    return Network(tuple(subs), cpl, name="full random")


def _random_graph(rng: np.random.Generator, N: int, directed: bool) -> nx.Graph:
    g = nx.gnp_random_graph(N, 0.5, seed=int(rng.integers(1 << 30)), directed=directed)
    return g


# ------------------------------------------------------------------ Subsystem validation
def test_valid_subsystem_keeps_matrices_and_sizes(rng):
    mats = _base_mats(rng)
    s = Subsystem("s1", **mats)
    assert (s.n, s.p, s.q, s.l, s.m) == (N_, P_, Q_, L_, M_)
    for k, v in mats.items():
        np.testing.assert_array_equal(getattr(s, k), v)
    assert s.has_feedthrough


WRONG_SHAPES = [
    # (name, wrong shape, expected shape in the message)
    ("L", (N_ + 1, P_), (N_, P_)),
    ("L", (N_ - 1, P_), (N_, P_)),
    ("W", (Q_, N_ + 1), (Q_, N_)),
    ("C", (L_, N_ + 2), (L_, N_)),
    ("B", (N_ + 1, M_), (N_, M_)),
    ("Z", (Q_, P_ + 1), (Q_, P_)),
    ("Z", (Q_ + 1, P_), (Q_, P_)),
    ("U", (Q_ + 1, M_), (Q_, M_)),
    ("E", (L_, P_ + 1), (L_, P_)),
    ("E", (L_ + 1, P_), (L_, P_)),
    ("D", (L_ + 1, M_), (L_, M_)),
]


@pytest.mark.parametrize(("name", "shape", "expected"), WRONG_SHAPES)
def test_wrong_shape_names_subsystem_matrix_and_shapes(rng, name, shape, expected):
    mats = _base_mats(rng)
    mats[name] = rng.standard_normal(shape)
    with pytest.raises(DimensionError, match=_shape_msg("plant7", name, expected, shape)):
        Subsystem("plant7", **mats)


@pytest.mark.parametrize("shape", [(2, 3), (3, 2), (1, 4)])
def test_non_square_A_rejected(rng, shape):
    mats = _base_mats(rng)
    mats["A"] = rng.standard_normal(shape)
    with pytest.raises(DimensionError,
                       match=rf"'plant7'.*matrix A.*square.*{re.escape(str(shape))}"):
        Subsystem("plant7", **mats)


def test_empty_A_rejected():
    with pytest.raises(DimensionError, match=r"'e'.*matrix A.*at least one state"):
        Subsystem("e", np.zeros((0, 0)), np.zeros((0, 1)), np.zeros((1, 0)), np.zeros((1, 0)))


@pytest.mark.parametrize("name", ["A", "L", "W", "C", "B", "Z", "U", "E", "D"])
@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
def test_non_finite_entries_rejected(rng, name, bad):
    mats = _base_mats(rng)
    mats[name][0, -1] = bad
    with pytest.raises(ValueError, match=rf"'s9', matrix {name}\b.*finite"):
        Subsystem("s9", **mats)


@pytest.mark.parametrize("name", ["A", "L", "W", "C", "B", "Z", "U", "E", "D"])
@pytest.mark.parametrize("bad", ["x", object(), [1.0, 2.0]])
def test_non_numeric_entries_rejected(rng, name, bad):
    mats = _base_mats(rng)
    arr = mats[name].astype(object)
    arr[0, 0] = bad
    mats[name] = arr.tolist()
    with pytest.raises(ValueError, match=rf"'s9', matrix {name}\b.*number"):
        Subsystem("s9", **mats)


@pytest.mark.parametrize("bad_id", ["", None, 3])
def test_bad_id_rejected(bad_id):
    with pytest.raises(ValueError, match="id must be a non-empty string"):
        Subsystem(bad_id, [[-1.0]], [[1.0]], [[1.0]], [[1.0]])


@pytest.mark.parametrize("name", ["A", "L", "W", "C", "Z", "B"])
def test_three_dimensional_array_rejected(rng, name):
    mats = _base_mats(rng)
    mats[name] = rng.standard_normal((2, 2, 2))
    with pytest.raises(DimensionError, match=rf"'s3', matrix {name}\b.*2-D.*\(2, 2, 2\)"):
        Subsystem("s3", **mats)


def test_one_dimensional_array_rejected():
    with pytest.raises(DimensionError, match=r"matrix L.*2-D.*\(2,\)"):
        Subsystem("s", -np.eye(2), [1.0, 1.0], [[1.0, 0.0]], [[1.0, 0.0]])


def test_scalars_are_one_by_one():
    s = Subsystem("s", -2.0, 1.0, 3.0, 4.0, B=5.0)
    assert (s.n, s.p, s.q, s.l, s.m) == (1, 1, 1, 1, 1)
    np.testing.assert_array_equal(s.A, [[-2.0]])
    np.testing.assert_array_equal(s.B, [[5.0]])


def test_optional_blocks_default_to_zeros(rng):
    A = rng.standard_normal((3, 3))
    s = Subsystem("s", A, rng.standard_normal((3, 2)), rng.standard_normal((4, 3)),
                  rng.standard_normal((5, 3)))
    assert s.m == 0
    expect = {"B": (3, 0), "Z": (4, 2), "U": (4, 0), "E": (5, 2), "D": (5, 0)}
    for k, shp in expect.items():
        mat = getattr(s, k)
        assert mat.shape == shp, k
        assert not np.any(mat), k
    assert not s.has_feedthrough
    assert set(s.matrices()) == set("ALWCBZUED")


def test_explicit_m_without_reference_blocks(rng):
    s = Subsystem("s", -np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((3, 2)), m=4)
    assert s.m == 4
    assert s.B.shape == (2, 4) and s.U.shape == (1, 4) and s.D.shape == (3, 4)
    assert not (np.any(s.B) or np.any(s.U) or np.any(s.D))


@pytest.mark.parametrize("given", ["B", "U", "D"])
def test_m_inferred_from_any_reference_block(rng, given):
    rows = {"B": 2, "U": 1, "D": 3}[given]
    mat = rng.standard_normal((rows, 5))
    s = Subsystem("s", -np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((3, 2)),
                  **{given: mat})
    assert s.m == 5
    np.testing.assert_array_equal(getattr(s, given), mat)
    for other in {"B", "U", "D"} - {given}:
        assert getattr(s, other).shape[1] == 5
        assert not np.any(getattr(s, other))


@pytest.mark.parametrize(("first", "second"), [("B", "U"), ("B", "D"), ("U", "D")])
def test_conflicting_reference_columns_rejected(rng, first, second):
    rows = {"B": 2, "U": 1, "D": 3}
    kw = {first: rng.standard_normal((rows[first], 2)),
          second: rng.standard_normal((rows[second], 3))}
    with pytest.raises(DimensionError, match=rf"'s', matrix {second}: expected 2 columns.*3"):
        Subsystem("s", -np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((3, 2)), **kw)


def test_m_conflicting_with_given_block(rng):
    with pytest.raises(DimensionError, match=r"matrix B: expected 3 columns.*found 2"):
        Subsystem("s", -np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((3, 2)),
                  B=np.ones((2, 2)), m=3)


def test_negative_m_rejected():
    with pytest.raises(ValueError, match="m must be >= 0"):
        Subsystem("s", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], m=-1)


def test_matrices_are_read_only(rng):
    s = Subsystem("s", -np.eye(2), np.ones((2, 1)), np.ones((1, 2)), np.ones((1, 2)))
    with pytest.raises(ValueError, match="read-only"):
        s.A[0, 0] = 5.0
    with pytest.raises(ValueError, match="read-only"):
        s.Z[0, 0] = 5.0


def test_input_array_is_copied(rng):
    A = -np.eye(2)
    s = Subsystem("s", A, np.ones((2, 1)), np.ones((1, 2)), np.ones((1, 2)))
    A[0, 0] = 100.0
    assert s.A[0, 0] == -1.0


# --------------------------------------------------------------------- Network validation
def _scalar(sid: str, a: float = -1.0, p: int = 1, q: int = 1) -> Subsystem:
    return Subsystem(sid, [[a]], np.ones((1, p)), np.ones((q, 1)), [[1.0]])


def test_network_keeps_order_and_couplings():
    subs = [_scalar("c"), _scalar("a"), _scalar("b")]
    net = Network(subs, {("a", "c"): [[0.5]], ("b", "a"): [[-2.0]]})
    assert net.ids == ("c", "a", "b")
    assert net.N == len(net) == 3
    assert set(net.couplings) == {("a", "c"), ("b", "a")}
    np.testing.assert_array_equal(net.couplings[("b", "a")], [[-2.0]])
    assert net["a"] is subs[1]
    assert net[2] is subs[2]


def test_duplicate_ids_rejected():
    with pytest.raises(ValueError, match=r"duplicate subsystem id 'a'"):
        Network([_scalar("a"), _scalar("b"), _scalar("a")])


def test_empty_network_rejected():
    with pytest.raises(ValueError, match="at least one subsystem"):
        Network([])


def test_non_subsystem_rejected():
    with pytest.raises(TypeError, match="Subsystem objects"):
        Network([_scalar("a"), "b"])  # type: ignore[list-item]


@pytest.mark.parametrize(("key", "bad", "role"),
                         [(("zz", "a"), "zz", "to"), (("a", "qq"), "qq", "from")])
def test_coupling_unknown_id_rejected(key, bad, role):
    with pytest.raises(ValueError, match=rf"unknown subsystem id '{bad}' \({role}\)"):
        Network([_scalar("a"), _scalar("b")], {key: [[1.0]]})


@pytest.mark.parametrize("shape", [(1, 3), (2, 1), (3, 2), (2, 4)])
def test_coupling_wrong_shape_rejected(rng, shape):
    # M_ab must be p_a x q_b = 2 x 3
    subs = [_scalar("a", p=2, q=1), _scalar("b", p=1, q=3)]
    with pytest.raises(DimensionError,
                       match=rf"coupling to 'a' from 'b', matrix M: expected shape "
                             rf"\(2, 3\), found {re.escape(str(shape))}"):
        Network(subs, {("a", "b"): rng.standard_normal(shape)})


def test_coupling_right_shape_accepted(rng):
    subs = [_scalar("a", p=2, q=1), _scalar("b", p=1, q=3)]
    M = rng.standard_normal((2, 3))
    net = Network(subs, {("a", "b"): M, ("b", "a"): rng.standard_normal((1, 1))})
    np.testing.assert_array_equal(net.couplings[("a", "b")], M)


def test_coupling_non_finite_rejected():
    with pytest.raises(ValueError, match=r"coupling to 'a' from 'b', matrix M.*finite"):
        Network([_scalar("a"), _scalar("b")], {("a", "b"): [[np.nan]]})


def test_coupling_given_twice_rejected():
    with pytest.raises(ValueError, match=r"coupling to 'a' from 'b' is given twice"):
        Network([_scalar("a"), _scalar("b")],
                [("a", "b", [[1.0]]), ("b", "a", [[1.0]]), ("a", "b", [[2.0]])])


def test_coupling_iterable_equals_mapping():
    subs = [_scalar("a"), _scalar("b")]
    n1 = Network(subs, [("a", "b", [[1.5]]), ("b", "a", [[-0.5]])])
    n2 = Network(subs, {("a", "b"): [[1.5]], ("b", "a"): [[-0.5]]})
    assert set(n1.couplings) == set(n2.couplings)
    for k in n1.couplings:
        np.testing.assert_array_equal(n1.couplings[k], n2.couplings[k])


def test_coupling_tuple_of_wrong_length_rejected():
    with pytest.raises(ValueError, match=r"must be \(to, from, M\)"):
        Network([_scalar("a"), _scalar("b")], [("a", "b")])


def test_zero_coupling_kept_but_no_edge():
    net = Network([_scalar("a"), _scalar("b"), _scalar("c")],
                  {("a", "b"): [[0.0]], ("b", "c"): [[2.0]]})
    assert ("a", "b") in net.couplings
    assert sorted(net.graph.edges()) == [(2, 1)]


def test_graph_edge_direction_from_sender_to_receiver():
    # M_ij couples w_j into v_i: edge j -> i
    net = Network([_scalar("s0"), _scalar("s1"), _scalar("s2")],
                  {("s2", "s0"): [[1.0]], ("s0", "s1"): [[1.0]]})
    assert sorted(net.graph.edges()) == [(0, 2), (1, 0)]
    assert [net.graph.nodes[k]["id"] for k in range(3)] == ["s0", "s1", "s2"]


@pytest.mark.parametrize(("cpl", "expected"), [
    ({("a", "b"): [[1.0]], ("b", "a"): [[2.0]]}, True),
    ({("a", "b"): [[1.0]]}, False),
    ({("a", "b"): [[1.0]], ("b", "a"): [[0.0]]}, False),
    ({("a", "a"): [[1.0]]}, True),
    ({}, True),
    ({("a", "b"): [[1.0]], ("b", "a"): [[1.0]], ("b", "c"): [[1.0]]}, False),
])
def test_is_symmetric(cpl, expected):
    net = Network([_scalar("a"), _scalar("b"), _scalar("c")], cpl)
    assert net.is_symmetric is expected


def test_random_undirected_network_is_symmetric_and_directed_path_is_not():
    assert random_network(nx.path_graph(4), seed=3).is_symmetric
    assert not random_network(nx.DiGraph([(0, 1), (1, 2)]), seed=3).is_symmetric


def test_positions_validation():
    net = Network([_scalar("a"), _scalar("b")])
    assert net.positions(["b", 0, "b"]) == (0, 1)
    with pytest.raises(ValueError, match="unknown subsystem id 'zz'"):
        net.positions(["zz"])
    with pytest.raises(ValueError, match="out of range"):
        net.positions([2])
    with pytest.raises(ValueError, match="at least one subsystem"):
        net.subnetwork([])


def test_has_algebraic_loops_and_feedthrough():
    plain = Network([_scalar("a")])
    assert not plain.has_algebraic_loops and not plain.has_feedthrough
    zsub = Subsystem("z", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[0.2]])
    esub = Subsystem("e", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], E=[[0.2]])
    assert Network([zsub]).has_algebraic_loops
    assert not Network([esub]).has_algebraic_loops
    assert Network([esub]).has_feedthrough


# --------------------------------------------------------- Sigma_I against hand assembly
def _compare_subnetwork(net: Network, pos: list[int], rng: np.random.Generator) -> None:
    ids = [net.ids[k] for k in pos]
    shuffled = list(rng.permutation(ids))
    sub = net.subnetwork(shuffled)
    assert sub.members == tuple(pos)
    assert list(sub.ids) == ids
    ref = _hand_closed_loop(net, pos)
    assert np.linalg.cond(ref["K"]) < 1e8  # the test data must be well-posed
    for name in ("A_cl", "B_cl", "C_cl", "D_cl"):
        np.testing.assert_allclose(getattr(sub, name), ref[name], rtol=RTOL, atol=ATOL,
                                   err_msg=f"{name} on {ids}")
    gx, gr = sub.w_map
    np.testing.assert_allclose(gx, ref["Gx"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(gr, ref["Gr"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(sub.phi, ref["phi"], rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(sub.spectral_abscissa(),
                               np.max(np.linalg.eigvals(ref["A_cl"]).real),
                               rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("directed", [True, False])
def test_sigma_I_random_network_matches_hand_assembly(seed, directed):
    rng = np.random.default_rng(1000 + seed)
    N = 5
    graph = _random_graph(rng, N, directed)
    net = random_network(graph, order=[1, 2, 3, 2, 1], inputs=2, outputs=2,
                         measurements=2, references=2, coupling=0.5, algebraic=0.4,
                         feedthrough=0.7, rng=rng)
    assert net.has_algebraic_loops and net.has_feedthrough
    for k in range(1, N + 1):
        for pos in itertools.combinations(range(N), k):
            _compare_subnetwork(net, list(pos), rng)


@pytest.mark.parametrize("seed", range(3))
def test_sigma_I_all_nine_matrices_and_self_couplings(seed):
    rng = np.random.default_rng(2000 + seed)
    graph = _random_graph(rng, 4, directed=True)
    net = _full_random_network(rng, graph, [2, 1, 3, 2], p=2, q=3, ll=2, m=2,
                               self_loops=True)
    for k in range(1, 5):
        for pos in itertools.combinations(range(4), k):
            _compare_subnetwork(net, list(pos), rng)
    # a single subsystem with a self-coupling is not just (A_i, C_i)
    single = net.subnetwork(["x0"])
    assert not np.allclose(single.A_cl, net["x0"].A)


def test_full_subnetwork_is_default(rng):
    net = _full_random_network(rng, nx.DiGraph([(0, 1), (1, 0)]), [2, 2])
    ref = _hand_closed_loop(net, [0, 1])
    np.testing.assert_allclose(net.subnetwork().A_cl, ref["A_cl"], rtol=RTOL, atol=ATOL)


def test_disconnected_subsystems_see_no_coupling(rng):
    # Sigma_{a, c} in a path a - b - c has no coupling: A_cl is blkdiag(A_a, A_c)
    net = random_network(nx.path_graph(3), order=2, algebraic=0.3, feedthrough=0.3, rng=rng)
    sub = net.subnetwork(["s1", "s3"])
    np.testing.assert_allclose(sub.A_cl, block_diag(net["s1"].A, net["s3"].A),
                               rtol=RTOL, atol=ATOL)
    np.testing.assert_allclose(sub.C_cl, block_diag(net["s1"].C, net["s3"].C),
                               rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("seed", range(3))
def test_without_algebraic_loops_A_cl_is_principal_submatrix(seed):
    rng = np.random.default_rng(3000 + seed)
    orders = [1, 3, 2, 2, 1]
    net = random_network(_random_graph(rng, 5, True), order=orders, inputs=2, outputs=1,
                         coupling=0.6, algebraic=0.0, feedthrough=0.8, rng=rng)
    full = net.subnetwork().A_cl
    np.testing.assert_allclose(full, _hand_closed_loop(net, list(range(5)))["A_cl"],
                               rtol=RTOL, atol=ATOL)
    off = _offsets(orders)
    for k in range(1, 5):
        for pos in itertools.combinations(range(5), k):
            idx = np.concatenate([np.arange(off[i], off[i + 1]) for i in pos])
            np.testing.assert_allclose(net.subnetwork(list(pos)).A_cl, full[np.ix_(idx, idx)],
                                       rtol=RTOL, atol=ATOL)


@pytest.mark.parametrize("algebraic", [0.0, 0.5])
@pytest.mark.parametrize("seed", range(3))
def test_directed_path_spectrum_is_union_of_singletons(seed, algebraic):
    rng = np.random.default_rng(4000 + seed)
    net = random_network(nx.DiGraph([(0, 1), (1, 2)]), order=[2, 3, 2], coupling=2.0,
                         algebraic=algebraic, feedthrough=0.5, rng=rng)
    full = net.subnetwork().A_cl
    # the coupling really acts (A_cl(full) is not block diagonal)
    assert np.abs(full - block_diag(*[s.A for s in net.subsystems])).max() > 1e-3
    union = np.concatenate([np.linalg.eigvals(net.subnetwork([k]).A_cl) for k in range(3)])
    singles = np.concatenate([np.linalg.eigvals(s.A) for s in net.subsystems])
    np.testing.assert_allclose(np.sort(union), np.sort(singles), rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(np.sort(np.linalg.eigvals(full)), np.sort(union),
                               rtol=1e-7, atol=1e-8)


def test_directed_cycle_spectrum_is_not_union_of_singletons(rng):
    # the contrast case: a cycle couples the blocks, so the spectra differ
    net = random_network(nx.DiGraph([(0, 1), (1, 2), (2, 0)]), order=2, coupling=2.0,
                         rng=rng)
    full = np.sort(np.linalg.eigvals(net.subnetwork().A_cl))
    union = np.sort(np.concatenate([np.linalg.eigvals(s.A) for s in net.subsystems]))
    assert np.abs(full - union).max() > 1e-3


# --------------------------------------------------------------------- well-posedness
def test_ill_posed_triangle():
    net = ill_posed_triangle()
    for bad in (["s1", "s2"], ["s2", "s3"]):
        sub = net.subnetwork(bad)
        assert not sub.is_well_posed()
        assert sub.well_posedness_rcond() <= WELL_POSED_RTOL
        with pytest.raises(IllPosedError, match=r"\['s\d', 's\d'\] is ill-posed"):
            _ = sub.A_cl
        with pytest.raises(IllPosedError, match="ill-posed"):
            sub.to_statespace()
    full = net.subnetwork()
    assert full.is_well_posed()
    ref = _hand_closed_loop(net, [0, 1, 2])
    np.testing.assert_allclose(full.A_cl, ref["A_cl"], rtol=RTOL, atol=ATOL)
    # I - Z M = [[1, -1, 0], [-1, 1, -1], [0, -1, 1]]: rcond from its singular values
    sv = np.linalg.svd(np.array([[1.0, -1, 0], [-1, 1, -1], [0, -1, 1]]), compute_uv=False)
    np.testing.assert_allclose(full.well_posedness_rcond(), sv[-1] / sv[0],
                               rtol=1e-12, atol=1e-14)
    for single in ("s1", "s2", "s3"):
        assert net.subnetwork([single]).is_well_posed()
    assert net.subnetwork(["s1", "s3"]).is_well_posed()


def _near_singular_network(rng: np.random.Generator, sigma: float
                           ) -> tuple[Network, np.ndarray, np.ndarray]:
    """Two subsystems (p = q = 2) whose I - Z M has singular values (1, .7, .4, sigma)."""
    def orth(k: int) -> np.ndarray:
        return np.linalg.qr(rng.standard_normal((k, k)))[0]

    phi = orth(4) @ np.diag([1.0, 0.7, 0.4, sigma]) @ orth(4).T
    Z1, Z2 = 0.8 * orth(2), 0.9 * orth(2)
    Z = block_diag(Z1, Z2)
    M = np.linalg.solve(Z, np.eye(4) - phi)
    subs = [Subsystem(f"s{k}", -np.eye(2) + 0.1 * rng.standard_normal((2, 2)),
                      rng.standard_normal((2, 2)), rng.standard_normal((2, 2)),
                      rng.standard_normal((1, 2)), Z=Zk) for k, Zk in ((1, Z1), (2, Z2))]
    cpl = {("s1", "s1"): M[:2, :2], ("s1", "s2"): M[:2, 2:],
           ("s2", "s1"): M[2:, :2], ("s2", "s2"): M[2:, 2:]}
    return Network(tuple(subs), cpl), Z, M


@pytest.mark.parametrize("sigma", [1e-13, 1e-6])
def test_near_singular_well_posedness_threshold(rng, sigma):
    """A tiny but nonzero smallest singular value is invertible (it is far above the
    rounding level), so Sigma_I is well-posed: the computed A_cl matches a hand assembly
    to the accuracy its conditioning allows."""
    net, Z, M = _near_singular_network(rng, sigma)
    sv = np.linalg.svd(np.eye(4) - Z @ M, compute_uv=False)
    np.testing.assert_allclose(sv[-1], sigma, rtol=0.05, atol=0)  # the construction worked
    np.testing.assert_allclose(sv[0], 1.0, rtol=1e-9, atol=0)
    sub = net.subnetwork()
    np.testing.assert_allclose(sub.well_posedness_rcond(), sigma, rtol=0.05, atol=0)
    assert sub.is_well_posed()
    ref = _hand_closed_loop(net, [0, 1])
    np.testing.assert_allclose(sub.A_cl, ref["A_cl"], rtol=1e4 * np.finfo(float).eps / sigma,
                               atol=1e-7)


def test_exactly_singular_is_ill_posed():
    """Z = 1 and M = 1 both ways: det(I - Z M) = 0 exactly (issue 10, finding 3)."""
    subs = [Subsystem(k, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[1.0]]) for k in "ab"]
    net = Network(subs, {("a", "b"): [[1.0]], ("b", "a"): [[1.0]]})
    sub = net.subnetwork()
    assert not sub.is_well_posed()
    with pytest.raises(IllPosedError, match="ill-posed"):
        _ = sub.A_cl
    with pytest.raises(IllPosedError):
        _ = sub.w_map
    assert net.subnetwork(["a"]).is_well_posed()


def test_acyclic_feedthrough_chain_is_well_posed_by_structure():
    """A one-way chain with Z = 20: I - Z M is unit triangular (det 1) although its
    condition number is about 20^N (issue 10, finding 2)."""
    n = 12
    subs = [Subsystem(f"s{k}", [[-1.0]], [[1.0]], [[1.0]], [[1.0]], Z=[[20.0]])
            for k in range(n)]
    net = Network(subs, {(f"s{k + 1}", f"s{k}"): [[1.0]] for k in range(n - 1)})
    sub = net.subnetwork()
    assert sub.well_posedness_rcond() < 1e-10          # the old rule called it ill-posed
    assert sub.is_well_posed()
    phi = np.eye(n) - sub.Z @ sub.M
    assert np.isclose(np.linalg.det(phi), 1.0)


def test_no_interconnection_signals_is_well_posed():
    s = Subsystem("a", [[-2.0]], np.zeros((1, 0)), np.zeros((0, 1)), [[1.0]])
    sub = Network([s]).subnetwork()
    assert sub.is_well_posed()
    np.testing.assert_array_equal(sub.A_cl, [[-2.0]])


# ----------------------------------------------------------------------- to_statespace
@pytest.mark.parametrize("seed", range(3))
def test_to_statespace_dc_gain(seed):
    rng = np.random.default_rng(5000 + seed)
    net = _full_random_network(rng, _random_graph(rng, 3, True), [2, 1, 2], m=2)
    for pos in ([0], [0, 2], [0, 1, 2]):
        sub = net.subnetwork(pos)
        ref = _hand_closed_loop(net, pos)
        assert abs(np.linalg.det(ref["A_cl"])) > 1e-6
        expected = -ref["C_cl"] @ np.linalg.solve(ref["A_cl"], ref["B_cl"]) + ref["D_cl"]
        sys = sub.to_statespace()
        assert isinstance(sys, control.StateSpace)
        assert (sys.ninputs, sys.noutputs, sys.nstates) == (
            expected.shape[1], expected.shape[0], ref["A_cl"].shape[0])
        np.testing.assert_allclose(np.asarray(sys.dcgain()).reshape(expected.shape),
                                   expected, rtol=1e-8, atol=1e-10)


@pytest.mark.parametrize(("a", "b", "c"), [(2.0, 3.0, 0.5), (0.5, -1.0, 4.0)])
def test_to_statespace_step_response_closed_form(a, b, c):
    s = Subsystem("a", [[-a]], np.zeros((1, 0)), np.zeros((0, 1)), [[c]], B=[[b]])
    sys = Network([s]).subnetwork().to_statespace()
    T = np.linspace(0.0, 5.0, 51)
    resp = control.step_response(sys, T=T)
    y = np.squeeze(resp.outputs)
    assert y.shape == T.shape
    pick = [0, 1, 5, 10, 20, 50]  # t = 0, 0.1, 0.5, 1, 2, 5
    T, y = T[pick], y[pick]
    np.testing.assert_allclose(y, c * b / a * (1 - np.exp(-a * T)), rtol=1e-8, atol=1e-10)


def test_to_statespace_without_references_adds_zero_input():
    s = Subsystem("a", [[-1.0]], [[1.0]], [[1.0]], [[1.0]])
    sys = Network([s]).subnetwork().to_statespace()
    assert sys.ninputs == 1
    np.testing.assert_array_equal(sys.B, [[0.0]])


# ---------------------------------------------------------------------------- restrict
@pytest.mark.parametrize("seed", range(3))
def test_restrict_equals_subnetwork(seed):
    rng = np.random.default_rng(6000 + seed)
    net = _full_random_network(rng, _random_graph(rng, 5, True), [1, 2, 3, 1, 2],
                               self_loops=True)
    for pos in ([1], [0, 3], [1, 2, 4], [0, 1, 2, 3, 4]):
        ids = [net.ids[k] for k in pos]
        small = net.restrict(ids[::-1])
        assert small.ids == tuple(ids)
        assert set(small.couplings) == {k for k in net.couplings
                                        if k[0] in ids and k[1] in ids}
        ref = _hand_closed_loop(net, pos)
        full = small.subnetwork()
        for name in ("A_cl", "B_cl", "C_cl", "D_cl"):
            np.testing.assert_allclose(getattr(full, name), ref[name], rtol=RTOL, atol=ATOL)


# ------------------------------------------------------------------ kernels batch gather
def _check_batches(net: Network, rtol_cl: float = 1e-9) -> int:
    N = net.N
    subsets = list(all_subsets(N))
    seen: dict[tuple[int, ...], int] = {}
    for batch in closed_loop_batches(net, subsets):
        assert batch.A_cl.shape[0] == batch.rows.shape[0] == batch.rcond.shape[0]
        for b, row in enumerate(batch.rows):
            key = tuple(int(x) for x in row)
            seen[key] = seen.get(key, 0) + 1
            st = _hand_stack(net, list(key))
            phi = np.eye(st["Z"].shape[0]) - st["Z"] @ st["M"]
            expected_rcond = 1.0 / np.linalg.cond(phi) if phi.size else 1.0
            np.testing.assert_allclose(batch.rcond[b], expected_rcond, rtol=1e-9, atol=1e-15)
            assert bool(batch.well_posed[b]) is bool(expected_rcond > WELL_POSED_RTOL)
            if batch.well_posed[b]:
                ref = _hand_closed_loop(net, list(key))
                np.testing.assert_allclose(batch.A_cl[b], ref["A_cl"], rtol=rtol_cl,
                                           atol=1e-10)
                np.testing.assert_allclose(batch.A_cl[b], net.subnetwork(key).A_cl,
                                           rtol=rtol_cl, atol=1e-10)
            else:
                assert np.all(np.isnan(batch.A_cl[b]))
    assert seen == dict.fromkeys(subsets, 1)
    return len(seen)


@pytest.mark.parametrize(("N", "seed"), [(4, 0), (5, 1), (6, 2), (6, 3)])
@pytest.mark.parametrize("directed", [True, False])
def test_closed_loop_batches_heterogeneous_with_algebraic_loops(N, seed, directed):
    rng = np.random.default_rng(7000 + seed)
    net = random_network(_random_graph(rng, N, directed), order=[1, 2, 3, 1, 2, 3][:N],
                         inputs=2, outputs=2, coupling=0.5, algebraic=0.5, feedthrough=0.5,
                         rng=rng)
    assert net.has_algebraic_loops
    assert _check_batches(net) == 2**N - 1


@pytest.mark.parametrize("seed", range(2))
def test_closed_loop_batches_without_algebraic_loops(seed):
    rng = np.random.default_rng(7100 + seed)
    net = random_network(_random_graph(rng, 5, True), order=[3, 1, 2, 2, 1], coupling=0.7,
                         rng=rng)
    assert not net.has_algebraic_loops
    assert _check_batches(net) == 31
    for batch in closed_loop_batches(net, list(all_subsets(5))):
        np.testing.assert_array_equal(batch.rcond, 1.0)


def test_closed_loop_batches_ill_posed_triangle():
    net = ill_posed_triangle()
    flags = {}
    for batch in closed_loop_batches(net, list(all_subsets(3))):
        for b, row in enumerate(batch.rows):
            flags[tuple(int(x) for x in row)] = bool(batch.well_posed[b])
    # det(I - Z M) on each subset, by hand: zero exactly on {s1, s2} and {s2, s3}
    assert flags == {(0,): True, (1,): True, (2,): True, (0, 1): False, (0, 2): True,
                     (1, 2): False, (0, 1, 2): True}
    _check_batches(net)


def test_closed_loop_batches_near_singular(rng):
    for sigma in (1e-13, 1e-6):
        net, _, _ = _near_singular_network(rng, sigma)
        batches = list(closed_loop_batches(net, [(0, 1)]))
        assert len(batches) == 1
        assert bool(batches[0].well_posed[0])
        np.testing.assert_allclose(batches[0].rcond[0], sigma, rtol=0.05, atol=0)
        # the conditioning widens the error scale of the block
        assert batches[0].scale is not None
        assert batches[0].scale[0] > 0.1 / sigma
