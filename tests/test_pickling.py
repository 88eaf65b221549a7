"""A used network pickles to the size of its matrices, not of its caches.

:class:`~retro_lmi.system.Network` and :class:`~retro_lmi.system.SubNetwork` cache their
stacks, coupling graph and closed-loop maps on the instance (and
:mod:`retro_lmi.kernels` caches the full closed loop there); a network is pickled to
every worker, so the caches must not travel with it (issue 12: a used
``radial_feeder(1000)`` pickled to 130-176 MiB).
"""

from __future__ import annotations

import pickle

import numpy as np

from retro_lmi.generators import radial_feeder
from retro_lmi.kernels import _full_closed_loop
from retro_lmi.resilience import check_exact

#: A used network may pickle to at most this many times a fresh one's size.
FACTOR = 3


def _use(net):
    """Fill every cache a run fills: stacks, graph, sub-network maps, kernel cache."""
    sub = net.subnetwork()
    filled = (net.stacked, net.graph, net.describe(), sub.A_cl, sub.C_cl, sub.D_cl,
              net.subnetwork(range(3)).A_cl, _full_closed_loop(net))
    assert all(x is not None for x in filled)
    assert "stacked" in net.__dict__ and "A_cl" in sub.__dict__
    return sub


def test_used_large_network_pickles_to_its_fresh_size():
    fresh = len(pickle.dumps(radial_feeder(300)))
    net = radial_feeder(300)
    _use(net)
    assert len(pickle.dumps(net)) <= FACTOR * fresh
    back = pickle.loads(pickle.dumps(net))
    assert back.ids == net.ids
    for k, v in net.stacked.items():
        np.testing.assert_array_equal(back.stacked[k], v)
    assert back.subnetwork().spectral_abscissa() == net.subnetwork().spectral_abscissa()


def test_used_subnetwork_pickles_without_its_caches():
    net = radial_feeder(300)
    fresh = len(pickle.dumps(net.subnetwork(range(5))))
    sub = _use(net)
    assert len(pickle.dumps(sub)) <= FACTOR * fresh
    back = pickle.loads(pickle.dumps(sub))
    assert back.members == sub.members
    np.testing.assert_array_equal(back.A_cl, sub.A_cl)


def test_unpickled_network_gives_the_same_check_exact_answer():
    # check_exact enumerates the N (N + 1) / 2 connected subsets of a path: N = 40 is
    # quick, N = 300 is not
    fresh = len(pickle.dumps(radial_feeder(40)))
    net = radial_feeder(40)
    before = check_exact(net)
    data = pickle.dumps(net)
    assert len(data) <= FACTOR * fresh
    after = check_exact(pickle.loads(data))
    assert after.holds == before.holds
    assert after.worst_abscissa == before.worst_abscissa
    assert after.worst_subset == before.worst_subset
