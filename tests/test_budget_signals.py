"""Budgets and signals that hold (issue 21, item 4).

* every solver call takes a time limit, and a solve stopped by it raises
  :class:`~retro_lmi.exceptions.SolverTimeLimit` (undecided, never infeasible);
* SIGTERM / SIGINT end a run within 2 s with the one line saying how to resume, also
  when the run is inside a long C call (where no Python signal handler runs): the
  ``retro-lmi`` process is a watchdog over the forked command (:func:`retro_lmi.cli.main`);
* ``check --budget B`` is a hard limit: an answer (or exit 3 with one line) within
  ``B + max(0.1 B, 5 s)``.

The wall-clock bounds asserted are the requirement's own (never tighter); the waits
before a signal are generous, and a run that happens to be in Python code when the
signal comes passes the same assertions (it ends by itself, faster).
"""

from __future__ import annotations

import json
import os
import pickle
import signal
import subprocess
import sys
import textwrap
import time
import warnings
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from retro_lmi import generators, lmi
from retro_lmi import io as rio
from retro_lmi.exceptions import (
    InfeasibleError,
    InvalidOptionError,
    SolverError,
    SolverTimeLimit,
    UndecidedError,
)
from retro_lmi.sdp import SparseSDP

pytestmark = pytest.mark.skipif(sys.platform == "win32", reason="POSIX signals")

RETRO_LMI = [sys.executable, "-m", "retro_lmi"]
#: The requirement: SIGINT / SIGTERM end any run within 2 s; 2 s more for a loaded
#: 2-core CI machine.
SIGNAL_BOUND = 2.0 + 2.0


def _acl(net: Any) -> Any:
    st = net.sparse
    return (st["A"] + st["L"] @ (st["M"] @ st["W"])).tocsr()


def _env() -> dict[str, str]:
    return {**os.environ, "PYTHONWARNINGS": "ignore"}


# ------------------------------------------------------------------ solver time limits
@pytest.fixture(scope="module")
def lyapunov_100() -> tuple[Any, list[int]]:
    """A block Lyapunov SDP of 100 blocks (200 states): about a second in CLARABEL,
    far more than the limits below."""
    net = generators.passive_network(100, topology="random", seed=1)
    return _acl(net), [s.n for s in net.subsystems]


def test_block_lyapunov_time_limit_raises_undecided(lyapunov_100):
    acl, sizes = lyapunov_100
    t0 = time.perf_counter()
    with pytest.raises(SolverTimeLimit, match="time limit of 0.05 s") as info:
        lmi.block_lyapunov_clarabel(acl, sizes, 1.0, time_limit=0.05)
    assert isinstance(info.value, UndecidedError)
    assert not isinstance(info.value, SolverError | InfeasibleError)
    assert info.value.time_limit == 0.05
    assert info.value.seconds is not None and info.value.seconds >= 0.05
    # CLARABEL stops after its setup and one iteration, long before the full solve
    assert time.perf_counter() - t0 < 60


def test_sparse_sdp_time_limit_raises_undecided(lyapunov_100):
    import scipy.sparse as sp

    acl, sizes = lyapunov_100
    n = acl.shape[0]
    sdp = SparseSDP()
    blocks = [sdp.add_block(k, trace_weight=1.0) for k in sizes]
    starts = np.concatenate([[0], np.cumsum(sizes)[:-1]])
    sdp.add_block_row_cone(blocks, starts, -acl, -sp.identity(n, format="csr"))
    for t in blocks:
        sdp.add_lower_bound(t, 1.0)
    with pytest.raises(SolverTimeLimit, match="sparse SDP"):
        sdp.solve(time_limit=0.05)


def test_a_time_limit_that_suffices_changes_nothing():
    P, status = lmi.block_lyapunov_clarabel(-np.eye(2), [1, 1], 1.0, time_limit=600.0)
    assert status == "optimal" and [round(float(p[0, 0]), 4) for p in P] == [1.0, 1.0]
    P, status = lmi.block_lyapunov_clarabel(-np.eye(2), [1, 1], 1.0, time_limit=np.inf)
    assert status == "optimal"


def _dense_lyapunov(n: int) -> Any:
    """``min trace P``, ``P >= I``, ``A^T P + P A <= -I`` for a dense random stable
    ``A`` of size ``n`` through cvxpy (n = 40: about a second or more in either
    solver)."""
    import cvxpy as cp

    rng = np.random.default_rng(0)
    A = rng.standard_normal((n, n))
    A -= (np.max(np.linalg.eigvals(A).real) + 1.0) * np.eye(n)
    P = cp.Variable((n, n), symmetric=True)
    return cp.Problem(cp.Minimize(cp.trace(P)), [P >> np.eye(n), A.T @ P + P @ A << -np.eye(n)])


@pytest.mark.parametrize("solver", ["CLARABEL", "SCS"])
def test_lmi_solve_time_limit_raises_undecided(solver):
    problem = _dense_lyapunov(40)
    with warnings.catch_warnings():  # cvxpy warns about a user-limit status
        warnings.simplefilter("ignore")
        with pytest.raises(SolverTimeLimit, match="time limit") as info:
            lmi.solve(problem, context="dense Lyapunov", solver=solver, time_limit=0.05)
    # no fallback was tried after the limit: one attempt, named in the message
    assert str(info.value).startswith("dense Lyapunov: the solver stopped")
    assert str(info.value).count(": optimal_inaccurate") + str(info.value).count(
        ": user_limit") + str(info.value).count(": solver_error") <= 1


def test_lmi_solve_with_a_sufficient_time_limit():
    import cvxpy as cp

    x = cp.Variable()
    info = lmi.solve(cp.Problem(cp.Minimize(x), [x >= 1]), context="t", time_limit=600.0)
    assert info.status == "optimal" and round(float(x.value), 6) == 1.0


@pytest.mark.parametrize("bad", [0, -1.0, float("nan"), "5", True])
def test_time_limit_must_be_positive(bad):
    import cvxpy as cp

    x = cp.Variable()
    with pytest.raises(InvalidOptionError, match="time_limit"):
        lmi.solve(cp.Problem(cp.Minimize(x), [x >= 1]), context="t", time_limit=bad)
    with pytest.raises(InvalidOptionError, match="time_limit"):
        lmi.block_lyapunov_clarabel(-np.eye(2), [1, 1], 1.0, time_limit=bad)


def test_time_limit_options_per_solver():
    assert lmi.time_limit_options("clarabel", 3.0) == {"time_limit": 3.0}
    assert lmi.time_limit_options("SCS", 3.0) == {"time_limit_secs": 3.0}
    assert lmi.time_limit_options("SCS", None) == {}


def test_solver_time_limit_pickles():
    exc = SolverTimeLimit("ctx: stopped", time_limit=2.0, seconds=2.5)
    back = pickle.loads(pickle.dumps(exc))
    assert (str(back), back.time_limit, back.seconds) == ("ctx: stopped", 2.0, 2.5)


def test_cli_maps_a_time_limit_to_undecided(monkeypatch):
    from typer.testing import CliRunner

    from retro_lmi import resilience
    from retro_lmi.cli import EXIT_UNDECIDED, app

    def out_of_time(*args: Any, **kwargs: Any) -> Any:
        raise SolverTimeLimit("Lyapunov certificate: the solver stopped at its time limit "
                              "of 5 s after 5.2 s: undecided, not infeasible; give it more "
                              "time (a larger --budget)", time_limit=5.0, seconds=5.2)

    monkeypatch.setattr(resilience, "check_assumption1", out_of_time)
    res = CliRunner().invoke(app, ["check", "--example", "path6", "-q"])
    assert res.exit_code == EXIT_UNDECIDED
    assert res.stderr.startswith("retro-lmi: undecided: Lyapunov certificate: the solver "
                                 "stopped at its time limit")
    assert res.stderr.count("\n") == 1


# ------------------------------------------------------- a run stuck inside a C call
#: ``retro-lmi check`` whose library call writes the checkpoint (and a temporary file,
#: a write in progress), says so in MARKER, then sits in a C loop that holds the GIL and
#: never returns: no Python signal handler and no Python thread can run in it.
STUCK = """
import collections, itertools, sys
from pathlib import Path
from retro_lmi import resilience
from retro_lmi.io import write_json_atomic

ck, marker = Path(sys.argv[1]), Path(sys.argv[2])

def stuck(*args, **kwargs):
    write_json_atomic(ck, {{"format": "retro-lmi/checkpoint@1"}})
    (ck.parent / ("." + ck.name + ".abcd_123.tmp")).write_text("half")
    marker.write_text("stuck")
    collections.deque(itertools.repeat(None), maxlen=0)

resilience.check_assumption1 = stuck
sys.argv = ["retro-lmi", "check", "--example", "path6", "--budget", "{budget}",
            "--checkpoint", str(ck), "-q"]
from retro_lmi.cli import main
main()
"""


def _start_stuck(tmp_path: Path, budget: float) -> tuple[subprocess.Popen[str], Path, Path]:
    script = tmp_path / "stuck.py"
    script.write_text(textwrap.dedent(STUCK.format(budget=budget)), encoding="utf-8")
    ck, marker = tmp_path / "ck.json", tmp_path / "marker"
    proc = subprocess.Popen([sys.executable, str(script), str(ck), str(marker)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=_env(), start_new_session=True)
    deadline = time.monotonic() + 120
    while not marker.exists() and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.05)
    assert proc.poll() is None and marker.exists(), proc.communicate()
    time.sleep(0.3)  # inside the C loop by now
    return proc, ck, marker


def _finish(proc: subprocess.Popen[str], timeout: float = 60) -> tuple[str, str, float]:
    t0 = time.monotonic()
    try:
        out, err = proc.communicate(timeout=timeout)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.communicate()
    return out, err, time.monotonic() - t0


def _no_process_left(pid: int) -> bool:
    """No process of the session ``pid`` started is left running."""
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    time.sleep(1.0)  # the killed child may still be being reaped
    try:
        os.killpg(pid, 0)
    except ProcessLookupError:
        return True
    return False


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_a_run_stuck_in_a_c_call(tmp_path, signum):
    proc, ck, _ = _start_stuck(tmp_path, 600)
    if signum == signal.SIGINT:  # Ctrl-C: the whole foreground group gets it
        os.killpg(proc.pid, signum)
    else:  # kill PID
        proc.send_signal(signum)
    out, err, seconds = _finish(proc)
    assert seconds < SIGNAL_BOUND, (seconds, err)
    assert proc.returncode == 128 + signum, err
    assert out == ""
    assert err == (f"retro-lmi: interrupted; progress saved in {ck}; resume with: "
                   f"retro-lmi check --example path6 --budget 600.0 --checkpoint {ck} "
                   "--quiet\n")
    # the checkpoint is whole; the temporary file of the write in progress is removed
    assert json.loads(ck.read_text(encoding="utf-8"))["format"] == "retro-lmi/checkpoint@1"
    assert not list(tmp_path.glob(".ck.json.*"))
    assert _no_process_left(proc.pid)


def test_hard_budget_ends_a_run_stuck_in_a_c_call(tmp_path):
    budget = 1.0
    t0 = time.monotonic()
    proc, ck, _ = _start_stuck(tmp_path, budget)
    out, err, _ = _finish(proc)
    seconds = time.monotonic() - t0
    # the requirement: never more than budget + max(10 %, 5 s)
    assert budget <= seconds < budget + 5.0, (seconds, err)
    assert proc.returncode == 3, err
    assert out == ""
    assert err.startswith("retro-lmi: undecided: the budget of 1 s ran out inside a "
                          "solver call (stopped after ")
    assert err.endswith(f"); rerun with a larger --budget to resume from {ck}: retro-lmi "
                        f"check --example path6 --budget 1.0 --checkpoint {ck} --quiet\n")
    assert err.count("\n") == 1
    assert _no_process_left(proc.pid)


# ------------------------------------------------- the network whose SDP takes minutes
@pytest.fixture(scope="module")
def slow_network(tmp_path_factory) -> Path:
    """300 passive units on a random graph, coupled symmetrically (``|M_ij|`` both
    ways, not skew): neither compositional certificate holds, and the block-diagonal
    Lyapunov SDP of its 600 states takes minutes (and GBs) in CLARABEL."""
    from retro_lmi.system import Network

    net = generators.passive_network(300, topology="random", seed=1)
    sym = Network(list(net.subsystems), {k: np.abs(v) for k, v in net.couplings.items()},
                  name="symmetric passive 300")
    path = tmp_path_factory.mktemp("slow") / "passive300.json"
    rio.write_system(path, sym)
    return path


def _tree_rss_mb(pid: int) -> float:
    """Resident memory of ``pid`` and its children, in MB (0 where unknown)."""
    total = 0.0
    for p in [pid, *_children(pid)]:
        try:
            with open(f"/proc/{p}/status", encoding="ascii") as f:
                for line in f:
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1]) / 1024
        except OSError:
            pass
    return total


def _children(pid: int) -> list[int]:
    try:
        with open(f"/proc/{pid}/task/{pid}/children", encoding="ascii") as f:
            return [int(x) for x in f.read().split()]
    except OSError:
        return []


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_a_real_long_solve(slow_network, tmp_path, signum):
    """``check --method certificate`` on the slow network: once the run is in the SDP
    (its memory grows past 400 MB; at most 20 s), the signal ends it within 2 s."""
    proc = subprocess.Popen([*RETRO_LMI, "check", str(slow_network), "--method",
                             "certificate", "--budget", "600", "--max-memory", "64GiB",
                             "-q"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            cwd=tmp_path, env=_env(), start_new_session=True)
    t0 = time.monotonic()
    while proc.poll() is None and time.monotonic() < t0 + 20 and (
            time.monotonic() < t0 + 3 or _tree_rss_mb(proc.pid) < 400):
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    if signum == signal.SIGINT:
        os.killpg(proc.pid, signum)
    else:
        proc.send_signal(signum)
    out, err, seconds = _finish(proc)
    assert seconds < SIGNAL_BOUND, (seconds, err)
    assert proc.returncode == 128 + signum, err
    assert out == ""
    assert err == ("retro-lmi: interrupted; nothing was saved; rerun with --checkpoint FILE "
                   f"to make it resumable: retro-lmi check {slow_network} --method "
                   "certificate --budget 600.0 --max-memory 64GiB --quiet\n")
    assert _no_process_left(proc.pid)


def test_budget_gives_an_answer_in_time(slow_network, tmp_path):
    """``check --budget 5`` on the slow network: an answer (a decision, or undecided
    with one line) within 10 s, plus the interpreter's start-up measured here."""
    t0 = time.monotonic()
    subprocess.run([*RETRO_LMI, "--help"], capture_output=True, check=True, env=_env())
    startup = time.monotonic() - t0
    t0 = time.monotonic()
    proc = subprocess.run([*RETRO_LMI, "check", str(slow_network), "--budget", "5", "-q"],
                          capture_output=True, text=True, cwd=tmp_path, env=_env(),
                          timeout=300)
    seconds = time.monotonic() - t0
    assert seconds < 10.0 + startup, (seconds, startup, proc.stderr)
    assert proc.returncode in (0, 1, 3), proc.stderr
    if proc.returncode == 3:
        assert "undecided" in proc.stdout + proc.stderr


# ------------------------------------------------------------------ the memory guard
def test_memory_estimate_grows_with_the_fill_in():
    """The estimate of the chordal SDP follows the fill-in: a path's cliques are pairs;
    a ring adds one chord per elimination; a complete graph is one clique of all."""
    from retro_lmi.memory import SDP_BYTES_FACTOR, SDP_BYTES_PER_NODE, chordal_sdp_bytes

    def svec2(k: int) -> float:
        return (k * (k + 1) / 2) ** 2

    n = 12
    path = chordal_sdp_bytes([3] * n, [(i, i + 1) for i in range(n - 1)])
    # min-degree elimination of a path: n - 1 bags of two nodes, the last one alone
    assert path == pytest.approx(n * SDP_BYTES_PER_NODE + 8 * SDP_BYTES_FACTOR * (
        (n - 1) * svec2(6) + svec2(3)))
    full = chordal_sdp_bytes([3] * n, [(i, j) for i in range(n) for j in range(i)])
    # a complete graph: the bags shrink by one node per elimination
    assert full == pytest.approx(n * SDP_BYTES_PER_NODE + 8 * SDP_BYTES_FACTOR * sum(
        svec2(3 * k) for k in range(1, n + 1)))
    assert chordal_sdp_bytes([3] * n, [(i, j) for i in range(n) for j in range(i)],
                             limit=full / 2) == float("inf")


def test_memory_guard_skips_the_sdps(slow_network):
    """With a small max_memory neither SDP is built: the certificates say so, and the
    route goes on (here to the exact check, undecided in its budget)."""
    from retro_lmi.resilience import check_assumption1
    from retro_lmi.resilience.certificates import (
        dissipativity_certificate,
        lyapunov_certificate,
        lyapunov_sdp_bytes,
    )

    net = rio.read_system(slow_network)
    need = lyapunov_sdp_bytes(net, limit=1e12)
    assert need > 1e8
    lc = lyapunov_certificate(net, max_memory=need / 2)
    assert (lc.holds, lc.status) == (False, "skipped_memory") and "max_memory" in lc.reason
    dc = dissipativity_certificate(net, max_memory=1e6)
    assert (dc.holds, dc.status) == (False, "skipped_memory")
    rep = check_assumption1(net, method="certificate", max_memory=1e6, budget=3.0)
    assert sum("skipped" in n for n in rep.notes) >= 2, rep.notes
    with pytest.raises(InvalidOptionError):
        check_assumption1(net, max_memory=-1.0)


def test_cli_max_memory_is_checked(tmp_path):
    proc = subprocess.run([*RETRO_LMI, "check", "--example", "path6", "--max-memory",
                           "lots", "-q"], capture_output=True, text=True, env=_env())
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1, proc.stderr
    assert "--max-memory" in proc.stderr


def test_a_certificate_time_limit_is_undecided_not_infeasible(slow_network):
    from retro_lmi.resilience.certificates import lyapunov_certificate

    net = rio.read_system(slow_network)
    lc = lyapunov_certificate(net, time_limit=0.05)
    assert (lc.holds, lc.status) == (False, "time_limit"), lc.reason


def test_watchdog_reads_the_childs_printed_note_before_printing(capsys):
    """The race of a loaded machine: the child has said "printed" (and printed its line)
    but the watchdog has not read the pipe yet when the grace ends. The watchdog ends the
    child and must not print the line a second time; without the note it prints it."""
    from retro_lmi.cli import _Watchdog

    for said in (True, False):
        child = subprocess.Popen(["sleep", "30"])
        read_end, write_end = os.pipe()
        os.set_blocking(read_end, False)
        if said:
            os.write(write_end, b'{"printed": true}\n')
        dog = _Watchdog(child.pid, read_end, time.monotonic())
        dog.signum, dog.signal_at = signal.SIGTERM, time.monotonic() - 10.0
        code = dog._decide(time.monotonic())
        os.close(write_end)
        os.close(read_end)
        assert code == 128 + signal.SIGTERM
        assert child.poll() is not None or child.wait(timeout=5) is not None
        err = capsys.readouterr().err
        assert ("interrupted" in err) is (not said), err
