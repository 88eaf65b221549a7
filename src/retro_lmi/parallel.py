"""Where chunks of work run: in this process, on a process pool, or on Dask.

:func:`map_chunks` runs ``func(network, *args)`` for every task and yields
``(task_id, result)`` as results arrive (in any order). Callers merge results with an
order-independent rule, so the verdicts do not depend on the backend.

Backends:

* ``serial`` (``jobs=1``): in this process;
* ``processes``: a :class:`concurrent.futures.ProcessPoolExecutor` with ``jobs``
  workers, the network sent once per worker;
* ``dask``: a ``dask.distributed`` client: an existing cluster (``scheduler=
  "tcp://host:port"``) or a ``LocalCluster`` with ``jobs`` workers; the network is
  scattered once to every worker. Needs the optional extra ``retro_lmi[dask]``.

``auto`` picks ``serial`` for ``jobs=1``, ``dask`` when a scheduler is given, and
``processes`` otherwise.
"""

from __future__ import annotations

import logging
from collections import deque
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait
from contextlib import contextmanager
from typing import Any

from .exceptions import InvalidOptionError
from .system import Network

__all__ = ["BACKENDS", "TaskPool", "map_chunks", "open_pool"]

logger = logging.getLogger(__name__)
logger.addHandler(logging.NullHandler())

BACKENDS = ("auto", "serial", "processes", "dask")
_THREAD_VARS = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
_WORKER_NETWORK: Network | None = None


def _init_worker(network: Network) -> None:
    global _WORKER_NETWORK
    _WORKER_NETWORK = network


def _call(func: Callable[..., Any], args: tuple[Any, ...]) -> Any:
    assert _WORKER_NETWORK is not None
    return func(_WORKER_NETWORK, *args)


def _call_with(func: Callable[..., Any], network: Network, args: tuple[Any, ...]) -> Any:
    return func(network, *args)


def resolve_backend(backend: str, jobs: int, scheduler: str | None) -> str:
    """The backend ``auto`` stands for, after checking the options.

    Examples
    --------
    >>> resolve_backend("auto", 1, None), resolve_backend("auto", 2, None)
    ('serial', 'processes')
    """
    if backend not in BACKENDS:
        raise InvalidOptionError(f"backend {backend!r}: use {', '.join(BACKENDS)}")
    if not isinstance(jobs, int) or jobs < 1:
        raise InvalidOptionError(f"jobs == {jobs!r}, must be an integer >= 1")
    if scheduler is not None and backend not in ("auto", "dask"):
        raise InvalidOptionError("a scheduler address needs the dask backend")
    if backend == "auto":
        if scheduler is not None:
            return "dask"
        return "serial" if jobs == 1 else "processes"
    return backend


def map_chunks(
    network: Network,
    func: Callable[..., Any],
    tasks: Iterable[tuple[Any, tuple[Any, ...]]],
    *,
    jobs: int = 1,
    backend: str = "auto",
    scheduler: str | None = None,
    max_in_flight: int | None = None,
) -> Iterator[tuple[Any, Any]]:
    """Run ``func(network, *args)`` for each ``(task_id, args)``; yield
    ``(task_id, result)`` as they finish.

    ``func`` must be a module-level function (picklable). At most ``max_in_flight``
    tasks (default ``4 * jobs``) are queued at once, so an enumeration of millions of
    subsets is never materialised.

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> sorted(map_chunks(radial_feeder(2), _n_states, [(0, ()), (1, ())]))
    [(0, 4), (1, 4)]
    """
    kind = resolve_backend(backend, jobs, scheduler)
    limit = max_in_flight or 4 * jobs
    if kind == "serial":
        for tid, args in tasks:
            yield tid, func(network, *args)
        return
    if kind == "processes":
        # fresh (spawned) workers with one BLAS thread each: N workers with several
        # BLAS threads each oversubscribe the cores and run slower than one process
        import multiprocessing as mp

        from .process_state import environ_set

        with environ_set({k: "1" for k in _THREAD_VARS}), ProcessPoolExecutor(
                max_workers=jobs, initializer=_init_worker, initargs=(network,),
                mp_context=mp.get_context("spawn")) as pool:
            yield from _drain(lambda a: pool.submit(_call, func, a), tasks, limit)
        return
    yield from _dask_map(network, func, tasks, jobs, scheduler, limit)


def _drain(submit: Callable[[tuple[Any, ...]], Future[Any]],
           tasks: Iterable[tuple[Any, tuple[Any, ...]]], limit: int
           ) -> Iterator[tuple[Any, Any]]:
    pending: dict[Future[Any], Any] = {}
    it = iter(tasks)
    exhausted = False
    while True:
        while not exhausted and len(pending) < limit:
            try:
                tid, args = next(it)
            except StopIteration:
                exhausted = True
                break
            pending[submit(args)] = tid
        if not pending:
            return
        done, _ = wait(list(pending), return_when=FIRST_COMPLETED)
        for fut in done:
            tid = pending.pop(fut)
            yield tid, fut.result()


def _dask_map(network: Network, func: Callable[..., Any],
              tasks: Iterable[tuple[Any, tuple[Any, ...]]], jobs: int,
              scheduler: str | None, limit: int) -> Iterator[tuple[Any, Any]]:
    with _dask_client(jobs, scheduler) as client:
        from distributed import as_completed

        net_f = client.scatter(network, broadcast=True)
        it = iter(tasks)
        ac = as_completed(loop=client.loop)
        ids: dict[Any, Any] = {}
        n = 0
        for tid, args in it:
            fut = client.submit(_call_with, func, net_f, args, pure=False)
            ids[fut.key] = tid
            ac.add(fut)
            n += 1
            if n >= limit:
                break
        for fut in ac:
            tid = ids.pop(fut.key)
            yield tid, fut.result()
            try:
                tid2, args2 = next(it)
            except StopIteration:
                continue
            nf = client.submit(_call_with, func, net_f, args2, pure=False)
            ids[nf.key] = tid2
            ac.add(nf)


@contextmanager
def _dask_client(jobs: int, scheduler: str | None) -> Iterator[Any]:
    """A ``dask.distributed`` client of the cluster at ``scheduler``, or of a
    ``LocalCluster`` of ``jobs`` single-threaded worker processes started (and closed)
    here."""
    try:
        from distributed import Client, LocalCluster
    except ImportError:
        raise ImportError("the dask backend needs dask.distributed: "
                          "pip install 'retro_lmi[dask]'") from None
    from .process_state import environ_set

    cluster = None
    if scheduler is None:
        # one BLAS thread per worker process (the workers are the parallelism; threaded
        # BLAS on small matrices oversubscribes the cores)
        with environ_set({k: "1" for k in _THREAD_VARS}):
            cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                                   dashboard_address=None, host="127.0.0.1")
        client = Client(cluster)
    else:
        client = Client(scheduler)
    try:
        yield client
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


class TaskPool:
    """Tasks ``func(network, *args)`` submitted one at a time, collected as they finish.

    Unlike :func:`map_chunks`, the caller decides after each result what to submit next
    (or what to cancel): the search of :mod:`retro_lmi.resilience.search` submits the
    subtrees of a part when the part's first stage asks for them. Made by
    :func:`open_pool`, which sends the network once per worker.

    Attributes
    ----------
    kind : str
        ``serial``, ``processes`` or ``dask``.
    slots : int
        Worker threads available (``jobs``, or the threads of an existing cluster).
    """

    kind = "serial"

    def __init__(self, network: Network, slots: int = 1) -> None:
        self.network, self.slots = network, slots
        self._queue: deque[tuple[int, Callable[..., Any], tuple[Any, ...]]] = deque()
        self._next = 0

    def _token(self) -> int:
        self._next += 1
        return self._next

    def submit(self, func: Callable[..., Any], args: tuple[Any, ...]) -> int:
        """Queue ``func(network, *args)`` (``func`` module-level); its token.

        Parameters
        ----------
        func : callable
        args : tuple

        Returns
        -------
        int
            The token :meth:`wait_any` reports the result under.
        """
        tok = self._token()
        self._queue.append((tok, func, args))
        return tok

    @property
    def pending(self) -> int:
        """Number of tasks submitted and neither collected nor cancelled."""
        return len(self._queue)

    def wait_any(self) -> list[tuple[int, Any]]:
        """Block until at least one task finishes; ``[(token, result), ...]``.

        Returns
        -------
        list of (int, object)
            Empty when nothing is pending. A task's exception is raised here.
        """
        if not self._queue:
            return []
        tok, func, args = self._queue.popleft()
        return [(tok, func(self.network, *args))]

    def cancel(self, token: int) -> None:
        """Forget a task: not started, it does not run; running, its result is dropped.

        Parameters
        ----------
        token : int
        """
        self._queue = deque(t for t in self._queue if t[0] != token)


class _FuturePool(TaskPool):
    """A :class:`TaskPool` on ``concurrent.futures`` or ``dask.distributed`` futures."""

    def __init__(self, kind: str, network: Network, slots: int,
                 submit: Callable[[Callable[..., Any], tuple[Any, ...]], Any],
                 wait_first: Callable[[list[Any]], Iterable[Any]],
                 cancel: Callable[[Any], None]) -> None:
        super().__init__(network, slots)
        self.kind = kind
        self._submit, self._wait_first, self._cancel = submit, wait_first, cancel
        self._futs: dict[int, Any] = {}

    def submit(self, func: Callable[..., Any], args: tuple[Any, ...]) -> int:
        tok = self._token()
        self._futs[tok] = self._submit(func, args)
        return tok

    @property
    def pending(self) -> int:
        return len(self._futs)

    def wait_any(self) -> list[tuple[int, Any]]:
        if not self._futs:
            return []
        done = set(self._wait_first(list(self._futs.values())))
        out = []
        for tok, fut in list(self._futs.items()):
            if fut in done:
                del self._futs[tok]
                out.append((tok, fut.result()))
        return out

    def cancel(self, token: int) -> None:
        fut = self._futs.pop(token, None)
        if fut is not None:
            self._cancel(fut)


@contextmanager
def open_pool(network: Network, *, jobs: int = 1, backend: str = "auto",
              scheduler: str | None = None) -> Iterator[TaskPool]:
    """A :class:`TaskPool` for ``network`` on the backend of :func:`resolve_backend`.

    ``processes``: a spawned pool of ``jobs`` one-BLAS-thread workers, the network sent
    once to each (initializer); ``dask``: a client of the cluster at ``scheduler``, or
    of a ``LocalCluster`` of ``jobs`` single-threaded worker processes started here, the
    network scattered once to every worker; ``serial``: tasks run in this process when
    collected. On exit unfinished tasks are cancelled (a process pool does not wait for
    the running ones) and a cluster started here is closed.

    Parameters
    ----------
    network : Network
    jobs : int
    backend : str
        One of :data:`BACKENDS`.
    scheduler : str, optional
        Address of an existing ``dask.distributed`` scheduler.

    Yields
    ------
    TaskPool

    Examples
    --------
    >>> from retro_lmi.generators import radial_feeder
    >>> with open_pool(radial_feeder(2)) as pool:
    ...     tok = pool.submit(_n_states, ())
    ...     pool.wait_any() == [(tok, 4)]
    True
    """
    kind = resolve_backend(backend, jobs, scheduler)
    if kind == "serial":
        yield TaskPool(network)
        return
    if kind == "processes":
        import multiprocessing as mp

        from .process_state import environ_set

        with environ_set({k: "1" for k in _THREAD_VARS}):
            ex = ProcessPoolExecutor(max_workers=jobs, initializer=_init_worker,
                                     initargs=(network,), mp_context=mp.get_context("spawn"))
            pool = _FuturePool(
                kind, network, jobs, lambda f, a: ex.submit(_call, f, a),
                lambda fs: wait(fs, return_when=FIRST_COMPLETED)[0],
                lambda fut: fut.cancel())
            try:
                yield pool
            finally:
                # running tasks whose results are no longer wanted are not waited for
                ex.shutdown(wait=pool.pending == 0, cancel_futures=True)
        return
    with _dask_client(jobs, scheduler) as client:
        from distributed import wait as dwait

        net_f = client.scatter(network, broadcast=True)
        slots = max(1, sum(client.nthreads().values())) if scheduler is not None else jobs
        pool = _FuturePool(
            kind, network, slots,
            lambda f, a: client.submit(_call_with, f, net_f, a, pure=False),
            lambda fs: dwait(fs, return_when="FIRST_COMPLETED").done,
            lambda fut: fut.cancel())
        try:
            yield pool
        finally:
            for tok in list(pool._futs):
                pool.cancel(tok)


def _n_states(network: Network) -> int:
    return network.dims["n"]
