"""Result objects (``retro_lmi.results.ResultMixin``): repr, ``_repr_html_``, ``to_dict``,
``to_frame``; ``Assumption1Report.smallest_unstable`` on hand-built networks."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

import retro_lmi as rl
from retro_lmi.observers.designs import Design, retrofit_design
from retro_lmi.resilience import Assumption1Report, check_assumption1
from retro_lmi.system import Network, Subsystem
from retro_lmi.verification import VerificationReport, verify_gains

pd = pytest.importorskip("pandas")

HOSTILE = "<b>x</b>"


def _one_unstable_pair(first: str = "s1") -> Network:
    """Three scalar subsystems ``-1`` with couplings ``s1 <-> s2`` (2, 2) and
    ``s2 <-> s3`` (-3, 3): every singleton, ``{s1, s3}``, ``{s2, s3}`` (eigenvalues
    ``-1 +/- 3i``) and the full network (``-1``, ``-1 +/- i sqrt 5``) are stable;
    ``{first, s2}`` (eigenvalues 1 and -3) is the only unstable sub-network."""
    ids = (first, "s2", "s3")
    subs = tuple(Subsystem(i, [[-1.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]]) for i in ids)
    cpl = {(first, "s2"): [[2.0]], ("s2", first): [[2.0]],
           ("s2", "s3"): [[-3.0]], ("s3", "s2"): [[3.0]]}
    return Network(subs, cpl, name="one unstable pair")


def _stable_pair() -> Network:
    """Two scalar subsystems ``-2`` coupled by 1 both ways: eigenvalues -1 and -3."""
    subs = tuple(Subsystem(i, [[-2.0]], [[1.0]], [[1.0]], [[1.0]], B=[[1.0]])
                 for i in (HOSTILE, "s2"))
    return Network(subs, {(HOSTILE, "s2"): [[1.0]], ("s2", HOSTILE): [[1.0]]})


def _all_subsets_unstable(net: Network) -> list[tuple[str, ...]]:
    """Unstable sub-networks by a literal loop over all subsets (numpy eigenvalues)."""
    import itertools

    out = []
    for k in range(1, net.N + 1):
        for sub in itertools.combinations(net.ids, k):
            if net.subnetwork(list(sub)).spectral_abscissa() >= 0:
                out.append(sub)
    return out


# --------------------------------------------------------------- Assumption1Report
@pytest.mark.parametrize("method", ["auto", "exact", "brute"])
def test_smallest_unstable_is_the_one_unstable_pair(method: str) -> None:
    net = _one_unstable_pair()
    assert _all_subsets_unstable(net) == [("s1", "s2")]
    rep = check_assumption1(net, method=method)  # type: ignore[arg-type]
    assert rep.verdict == "fails" and not rep.holds
    assert rep.smallest_unstable is not None
    assert tuple(rep.smallest_unstable) == ("s1", "s2")
    assert rep.to_dict()["smallest_unstable"] == ["s1", "s2"]
    assert rep.to_frame().loc[0, "smallest_unstable"] == ("s1", "s2")


def test_smallest_unstable_is_none_when_assumption1_holds() -> None:
    rep = rl.check(_stable_pair())
    assert rep.holds and rep.verdict == "holds"
    assert rep.smallest_unstable is None
    assert rep.worst_subset  # an attained worst sub-network is named
    frame = rep.to_frame()
    assert frame.loc[0, "smallest_unstable"] is None


def test_assumption1_repr_contains_the_verdict() -> None:
    for net, verdict in ((_one_unstable_pair(), "fails"), (_stable_pair(), "holds")):
        rep = rl.check(net)
        text = repr(rep)
        assert text.startswith("Assumption1Report(")
        assert f"verdict={verdict}" in text
        assert "\n" not in text


def test_assumption1_html_escapes_a_hostile_id() -> None:
    rep = rl.check(_one_unstable_pair(HOSTILE))
    assert tuple(rep.smallest_unstable or ()) == (HOSTILE, "s2")
    page = rep._repr_html_()
    assert HOSTILE not in page
    assert "&lt;b&gt;x&lt;/b&gt;" in page
    assert "fails" in page


def test_assumption1_frame_is_one_row_of_the_report_numbers() -> None:
    rep = check_assumption1(_one_unstable_pair(), method="brute")
    frame = rep.to_frame()
    assert frame.shape[0] == 1
    row = frame.iloc[0]
    assert row["verdict"] == rep.verdict and bool(row["holds"]) is rep.holds
    assert row["worst_abscissa"] == rep.worst_abscissa
    assert row["worst_abscissa"] == pytest.approx(1.0, abs=1e-12)
    assert row["worst_subset"] == tuple(rep.worst_subset)
    for key in ("n_unstable", "n_ill_posed", "n_undecided", "subsets_checked",
                "subsets_total"):
        assert row[key] == getattr(rep, key), key
    assert (row["subsets_checked"], row["subsets_total"], row["n_unstable"]) == (7, 7, 1)


def test_assumption1_to_dict_keys_unchanged() -> None:
    keys = {"assumption1", "verdict", "reason", "advice", "n_undecided", "undecided_subset",
            "decided_by", "well_posed", "worst_abscissa", "worst_subset",
            "smallest_unstable", "ill_posed_subsets", "n_ill_posed", "n_unstable",
            "subsets_checked", "subsets_total", "method", "seconds", "worst_is_bound",
            "notes", "certified_margin", "lmis_solved", "components", "witness", "open_parts",
            "best_candidate", "certificate", "time_base", "dt"}
    rep = rl.check(_stable_pair())
    assert isinstance(rep, Assumption1Report)
    assert set(rep.to_dict()) == keys
    json.dumps(rep.to_dict(), allow_nan=False)


# --------------------------------------------------------------------------- Design
def test_design_repr_dict_and_frame() -> None:
    net = rl.load_example("path6")
    d = retrofit_design(net)
    assert isinstance(d, Design)
    text = repr(d)
    assert text.startswith("Design(") and "design=retrofit" in text
    assert f"status={d.status}" in text and "\n" not in text
    data = d.to_dict()
    json.dumps(data, allow_nan=False)
    assert data["design"] == "retrofit" and set(data["gains"]) == set(net.ids)
    for k, h in d.gains.items():
        np.testing.assert_array_equal(np.asarray(data["gains"][k]), h)
    frame = d.to_frame()
    assert frame.shape[0] == net.N
    assert list(frame["subsystem"]) == list(d.gains)
    for _, row in frame.iterrows():
        h = d.gains[row["subsystem"]]
        assert (row["n"], row["l"]) == h.shape
        assert row["gain_norm"] == float(np.linalg.norm(h, 2))
        assert row["local_abscissa"] == d.local[row["subsystem"]].abscissa


def test_design_html_escapes_a_hostile_id() -> None:
    d = Design("zero", {HOSTILE: np.zeros((1, 1))}, notes=[f"note on {HOSTILE}"])
    page = d._repr_html_()
    assert HOSTILE not in page
    frame = d.to_frame()
    assert frame.loc[0, "subsystem"] == HOSTILE and frame.loc[0, "gain_norm"] == 0.0
    assert math.isnan(frame.loc[0, "local_abscissa"])


# --------------------------------------------------------------- VerificationReport
def test_verification_repr_html_and_frame() -> None:
    net = _one_unstable_pair(HOSTILE)
    gains = {k: np.zeros((1, 1)) for k in net.ids}
    rep = verify_gains(net, gains)
    assert isinstance(rep, VerificationReport)
    assert rep.verdict == "fails"
    assert "verdict=fails" in repr(rep) and repr(rep).startswith("VerificationReport(")
    assert "design=retrofit" in repr(rep["retrofit"])
    page = rep._repr_html_()
    assert HOSTILE not in page and "fails" in page
    assert HOSTILE not in rep["zero"]._repr_html_()
    frame = rep.to_frame()
    assert list(frame["design"]) == list(rep.results)
    assert frame.shape[0] == len(rep.results) == 3
    for _, row in frame.iterrows():
        r = rep[row["design"]]
        assert row["status"] == r.status
        assert row["worst_abscissa"] == r.worst_abscissa
        assert row["n_unstable"] == r.n_unstable
        assert row["subsets_checked"] == r.subsets_checked
        assert row["worst_subset"] == tuple(r.worst_subset)
    zero = frame.set_index("design").loc["zero"]
    assert zero["status"] == "unstable" and zero["n_unstable"] == 1
    assert zero["smallest_unstable"] == (HOSTILE, "s2")
    assert zero["worst_abscissa"] == pytest.approx(1.0, abs=1e-12)
    assert math.isnan(zero["theorem_max_error"])
    # to_dict is the verify --json object (unchanged)
    json.dumps(rep.to_dict(), allow_nan=False)
    assert rep.to_dict()["verdict"] == "fails"


def test_verification_frame_of_a_verified_design() -> None:
    net = rl.load_example("path6")
    rep = verify_gains(net, retrofit_design(net).gains, designs=("retrofit",))
    assert rep.passed and "verdict=verified" in repr(rep)
    frame = rep.to_frame()
    assert frame.shape[0] == 1
    row = frame.iloc[0]
    r = rep["retrofit"]
    assert row["status"] == "stable"
    assert row["worst_abscissa"] == r.worst_abscissa
    assert row["theorem_max_error"] == r.theorem_max_error
    assert row["retrofit_condition_max"] == r.retrofit_condition_max
