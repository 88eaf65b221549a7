"""Process-wide state (environment variables, umask) changes only inside a context that
restores it, also on an exception and with threads (:mod:`retro_lmi.process_state`),
and the modules that changed it by hand (``parallel``, ``io``) use it."""

from __future__ import annotations

import os
import re
import threading
from pathlib import Path
from typing import Any

import pytest

import retro_lmi.parallel as parallel
from retro_lmi import process_state as ps
from retro_lmi.generators import radial_feeder
from retro_lmi.io import write_json_atomic

SRC = Path(__file__).resolve().parents[1] / "src" / "retro_lmi"
VAR, OTHER = "RETRO_LMI_TEST_VAR", "RETRO_LMI_TEST_OTHER"


def test_environ_set_restores_set_and_unset_variables(monkeypatch: pytest.MonkeyPatch
                                                      ) -> None:
    monkeypatch.setenv(VAR, "before")
    monkeypatch.delenv(OTHER, raising=False)
    with ps.environ_set({VAR: "1", OTHER: "2"}):
        assert (os.environ[VAR], os.environ[OTHER]) == ("1", "2")
    assert os.environ[VAR] == "before" and OTHER not in os.environ
    assert not ps._ENV_STACK and not ps._ENV_ORIGINAL


def test_environ_set_restores_on_an_exception(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(VAR, "before")
    with pytest.raises(RuntimeError, match="boom"), ps.environ_set({VAR: "1"}):
        raise RuntimeError("boom")
    assert os.environ[VAR] == "before" and not ps._ENV_STACK


def test_environ_set_nested_blocks(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(VAR, raising=False)
    with ps.environ_set({VAR: "outer"}):
        with ps.environ_set({VAR: "inner"}):
            assert os.environ[VAR] == "inner"
        assert os.environ[VAR] == "outer"
    assert VAR not in os.environ


def test_environ_set_overlapping_threads_restore_the_original(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """Two threads whose blocks overlap and end in the other order than they began:
    a save-and-restore by hand would leave the first thread's value behind."""
    monkeypatch.setenv(VAR, "original")
    a_in, b_in, a_out = threading.Event(), threading.Event(), threading.Event()
    seen: dict[str, str | None] = {}

    def first() -> None:
        with ps.environ_set({VAR: "a"}):
            a_in.set()
            b_in.wait(5)
        a_out.set()

    def second() -> None:
        a_in.wait(5)
        with ps.environ_set({VAR: "b"}):
            b_in.set()
            a_out.wait(5)
            seen["b after a left"] = os.environ.get(VAR)

    threads = [threading.Thread(target=first), threading.Thread(target=second)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(10)
    assert seen == {"b after a left": "b"}
    assert os.environ[VAR] == "original" and not ps._ENV_STACK


def test_many_threads_leave_the_environment_as_it_was(monkeypatch: pytest.MonkeyPatch
                                                      ) -> None:
    monkeypatch.delenv(VAR, raising=False)
    start = threading.Barrier(8)

    def work(k: int) -> None:
        start.wait(5)
        for _ in range(200):
            with ps.environ_set({VAR: str(k)}):
                assert os.environ.get(VAR) is not None

    threads = [threading.Thread(target=work, args=(k,)) for k in range(8)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(30)
    assert VAR not in os.environ and not ps._ENV_STACK


def test_umask_set_restores_also_on_an_exception() -> None:
    before = ps.current_umask()
    with ps.umask_set(0o077) as old:
        assert old == before and ps.current_umask() == 0o077
    assert ps.current_umask() == before
    with pytest.raises(ValueError, match="boom"), ps.umask_set(0o027):
        raise ValueError("boom")
    assert ps.current_umask() == before


def test_current_umask_without_proc(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """Where the system does not report it, the round trip (under the lock) gives the
    same answer and leaves the umask unchanged."""
    with_proc = ps.current_umask()
    monkeypatch.setattr(ps, "PROC_STATUS", str(tmp_path / "missing"))
    assert ps.current_umask() == with_proc
    with ps.umask_set(0o077):
        assert ps.current_umask() == 0o077   # the lock is reentrant
    assert ps.current_umask() == with_proc


def test_new_file_mode_follows_the_umask(tmp_path: Path) -> None:
    with ps.umask_set(0o027):
        path = write_json_atomic(tmp_path / "x.json", {"a": 1})
    assert path.stat().st_mode & 0o777 == 0o640


def test_process_backend_sets_one_blas_thread_and_restores(
        monkeypatch: pytest.MonkeyPatch) -> None:
    """The process backend sets the BLAS thread variables while its pool exists and
    restores them, also when the pool fails."""
    for k in parallel._THREAD_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv(parallel._THREAD_VARS[0], "7")
    inside: dict[str, str | None] = {}

    class FailingPool:
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            inside.update({k: os.environ.get(k) for k in parallel._THREAD_VARS})
            raise OSError("no processes here")

    monkeypatch.setattr(parallel, "ProcessPoolExecutor", FailingPool)
    with pytest.raises(OSError, match="no processes here"):
        list(parallel.map_chunks(radial_feeder(2), parallel._n_states, [(0, ())],
                                 backend="processes", jobs=2))
    assert inside == dict.fromkeys(parallel._THREAD_VARS, "1")
    assert os.environ[parallel._THREAD_VARS[0]] == "7"
    assert all(k not in os.environ for k in parallel._THREAD_VARS[1:])


def test_no_global_state_changed_outside_the_context() -> None:
    """``os.environ`` writes and ``os.umask`` calls live only in process_state (the
    resilience package is checked by its own owner)."""
    pattern = re.compile(r"os\.umask\(|os\.environ\s*\[[^\]]*\]\s*=|os\.environ\.(update|pop|"
                         r"setdefault|clear|__setitem__)|os\.putenv|os\.unsetenv")
    found = [f"{p.relative_to(SRC)}:{k}" for p in SRC.rglob("*.py")
             if p.name != "process_state.py" and "resilience" not in p.parts
             for k, line in enumerate(p.read_text(encoding="utf-8").splitlines(), 1)
             if pattern.search(line)]
    assert found == []
