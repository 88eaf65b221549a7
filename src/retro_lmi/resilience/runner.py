"""The chunk runner: checkpoints, early stop at the first failure, time budget, progress.

A route (:func:`~retro_lmi.resilience.check_exact`,
:func:`~retro_lmi.resilience.check_brute_force`) cuts its work into numbered chunks,
each summarised by a function returning a :class:`~retro_lmi.resilience.summary.SubsetSummary`;
:func:`_run_chunks` maps them (in this process or on workers, see
:mod:`retro_lmi.parallel`), merges the summaries, saves a checkpoint at least every
2 s, and stops on request; :func:`_finish` turns the outcome into a report.
"""

from __future__ import annotations

import copy
import math
import time
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np

from ..exceptions import FormatError, InvalidOptionError
from ..system import Network
from .report import Assumption1Report, _report_from, resume_advice
from .summary import Subset, SubsetSummary

__all__ = ["CHECKPOINT_FORMAT", "CHUNK_COST"]

CHECKPOINT_FORMAT = "retro-lmi/checkpoint@1"


def _fingerprint(network: Network, kind: str, margin: float, rtol: float | None,
                 chunk: int, exact_step: bool = True) -> str:
    import hashlib
    import json

    from ..io import system_to_dict

    options: dict[str, Any] = {"system": system_to_dict(network), "kind": kind,
                               "margin": margin, "rtol": rtol, "chunk": chunk}
    if not exact_step:   # (the default keeps the fingerprints of older checkpoints)
        options["exact_step"] = False
    blob = json.dumps(options, sort_keys=True)
    return hashlib.sha256(blob.encode()).hexdigest()


def read_checkpoint(path: Any, fmt: str, fingerprint: str) -> dict[str, Any] | None:
    """The JSON of the checkpoint ``path`` in format ``fmt`` written for ``fingerprint``
    (None when the file does not exist); a FormatError naming the file and the way out
    when it is unreadable, of another format, or of another system or options."""
    import json
    from pathlib import Path

    p = Path(path)
    if not p.exists():
        return None
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, ValueError) as exc:
        raise FormatError(f"checkpoint {p}: unreadable ({exc}); remove it to start over"
                         ) from None
    if not isinstance(data, dict) or data.get("format") != fmt:
        raise FormatError(f"checkpoint {p}: not a {fmt} file")
    if data.get("fingerprint") != fingerprint:
        raise FormatError(f"checkpoint {p} belongs to another system, method or options; "
                         "remove it or give another checkpoint= file")
    return data


def _load_checkpoint(path: Any, fingerprint: str) -> tuple[set[int], SubsetSummary]:
    data = read_checkpoint(path, CHECKPOINT_FORMAT, fingerprint)
    if data is None:
        return set(), SubsetSummary()
    p = path
    summary = data.get("summary")
    missing = {"checked", "worst_value", "worst", "n_unstable", "smallest_unstable",
               "n_ill_posed", "ill_posed", "n_undecided", "undecided"} - set(summary or {})
    if missing:
        raise FormatError(f"checkpoint {p}: its summary lacks {', '.join(sorted(missing))} "
                         "(written by another version of retro_lmi); remove it to start over")
    return {int(x) for x in data["done"]}, SubsetSummary.from_json(data["summary"])


def _save_checkpoint(path: Any, fingerprint: str, kind: str, done: set[int],
                     summary: SubsetSummary, complete: bool) -> None:
    from ..io import write_json_atomic

    write_json_atomic(path, {"format": CHECKPOINT_FORMAT, "kind": kind,
                             "fingerprint": fingerprint, "complete": complete,
                             "done": sorted(done), "summary": summary.to_json()})


def _run_chunks(
    network: Network,
    kind: str,
    tasks: Iterable[tuple[int, tuple[Any, ...]]],
    func: Callable[..., SubsetSummary],
    *,
    margin: float,
    rtol: float | None,
    chunk: int,
    jobs: int,
    backend: str,
    scheduler: str | None,
    checkpoint: Any,
    first_failure: bool,
    progress: Callable[[int], None] | None,
    deadline: float | None = None,
    exact_step: bool = True,
) -> tuple[SubsetSummary, str, int]:
    """Run the chunk tasks, merging summaries; checkpoint and stop early on request.

    ``deadline`` (a ``time.perf_counter()`` value) stops the run after the chunk that
    passes it; ``exact_step`` (part of the checkpoint's fingerprint) is the option the
    tasks were built with. Returns the merged summary, why the run stopped early (``""``,
    ``"first_failure"`` or ``"budget"``), and how many chunks were taken from the
    checkpoint.
    """
    from ..parallel import map_chunks

    fp = _fingerprint(network, kind, margin, rtol, chunk, exact_step)
    done: set[int] = set()
    total = SubsetSummary()
    if checkpoint is not None:
        done, total = _load_checkpoint(checkpoint, fp)
    resumed = len(done)
    if progress is not None and total.checked:
        progress(total.checked)
    stop = "first_failure" if first_failure and (total.n_unstable > 0 or
                                                 total.n_ill_posed > 0) else ""
    todo = ((tid, args) for tid, args in tasks if tid not in done)
    last = time.perf_counter()
    complete = False
    # the merged summary and the finished chunks change together in ONE assignment: a
    # signal (SIGTERM, Ctrl-C) raises between two bytecodes, and a checkpoint whose
    # summary holds a chunk that "done" lacks (or the reverse, or a half-merged summary)
    # would recount or lose that chunk on resume
    state = (total, frozenset(done))
    try:
        if not stop:
            for tid, part in map_chunks(network, func, todo, jobs=jobs, backend=backend,
                                        scheduler=scheduler):
                state = (copy.deepcopy(state[0]).merge(part), state[1] | {int(tid)})
                total, done = state[0], set(state[1])
                if progress is not None:
                    progress(part.checked)
                if checkpoint is not None and time.perf_counter() - last > 2.0:
                    _save_checkpoint(checkpoint, fp, kind, done, total, False)
                    last = time.perf_counter()
                if first_failure and (part.n_unstable or part.n_ill_posed):
                    stop = "first_failure"
                    break
                if deadline is not None and time.perf_counter() > deadline:
                    stop = "budget"
                    break
        complete = not stop
    finally:
        if checkpoint is not None:
            _save_checkpoint(checkpoint, fp, kind, set(state[1]), state[0], complete)
    return state[0], stop, resumed



#: Largest work per exact-check chunk, in units of (states of a sub-network)^3.
CHUNK_COST = 2e8


def _cost_chunks(network: Network, subsets: Iterable[Subset], max_count: int
                 ) -> Iterator[list[Subset]]:
    """Chunks of at most ``max_count`` subsets and about :data:`CHUNK_COST` work
    (an eigenvalue problem of size d costs ~d^3), so that parallel workers get
    balanced shares even when the largest sub-networks come first."""
    sizes = np.diff(network.offsets["n"])
    uniform = bool(np.all(sizes == sizes[0]))
    chunk: list[Subset] = []
    cost = 0.0
    for sub in subsets:
        d = len(sub) * int(sizes[0]) if uniform else int(sizes[list(sub)].sum())
        chunk.append(sub)
        cost += float(d) ** 3
        if len(chunk) >= max_count or cost >= CHUNK_COST:
            yield chunk
            chunk, cost = [], 0.0
    if chunk:
        yield chunk



def _run_notes(stop: str, resumed: int) -> list[str]:
    notes = []
    if stop == "first_failure":
        notes.append("stopped at the first failure (first_failure=True): counts are partial "
                     "and smallest_unstable is the smallest found so far")
    if stop == "budget":
        notes.append("stopped when the time budget ran out: counts are partial")
    if resumed:
        notes.append(f"resumed from a checkpoint ({resumed} chunks already done)")
    return notes


def _check_options(margin: float, jobs: int) -> None:
    if not (isinstance(margin, int | float) and math.isfinite(margin) and margin >= 0):
        raise InvalidOptionError(f"margin == {margin!r}, must be a finite number >= 0")
    if not isinstance(jobs, int) or jobs < 1:
        raise InvalidOptionError(f"jobs == {jobs!r}, must be an integer >= 1")


def _check_budget(budget: float | None) -> None:
    if budget is not None and not (isinstance(budget, int | float) and budget > 0
                                   and math.isfinite(budget)):
        raise InvalidOptionError(f"budget == {budget!r}, must be a finite number of "
                                 "seconds > 0")


def _finish(network: Network, s: SubsetSummary, method: str, t0: float, stop: str,
            resumed: int, budget: float | None, checkpoint: Any) -> Assumption1Report:
    """Report of a chunked run (complete, stopped at a failure, or out of budget)."""
    again = resume_advice(checkpoint)
    return _report_from(
        network, s, method, time.perf_counter() - t0, _run_notes(stop, resumed),
        complete=stop != "budget",
        incomplete_reason=(f"the time budget of {budget:g} s ran out after "
                           f"{s.checked:,} sub-networks, none unstable or ill-posed so far"
                           if stop == "budget" and budget is not None else ""),
        incomplete_advice=again + "; method='certificate' may decide without enumeration")

