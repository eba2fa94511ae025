"""Where the benchmark's pure tasks run: inline, a local process pool, or a Dask cluster.

Every task is a pure function of its own seed, so the results are the same bytes whatever runs them
(tests compare a 2-worker Dask LocalCluster with the local pool).  Tasks are grouped in chunks so that
scheduling costs little beside a run; a chunk that fails (a worker killed, say) is retried once, then
reported as failed (its tasks' results are None), never silently lost.

Every wait on the network has a deadline: an existing scheduler (``--scheduler``) must be a ``tcp://`` or
``tls://`` address and answer a Dask identity request within :data:`CONNECT_TIMEOUT_S` (a port that
accepts and never answers, or answers with something else than Dask, is refused with one line), setting
up the workers must finish within :data:`SETUP_TIMEOUT_S`, and a map whose scheduler stops answering for
:data:`LOST_SCHEDULER_S` is abandoned with one line instead of waiting for ever.

Local workers start with one BLAS thread each (on 2 cores, one OpenBLAS pool per worker stalls small
solves by milliseconds: measured 2.9-6.7 ms per DARE with two workers, 0.56 ms alone) and die with
their parent (Linux ``PR_SET_PDEATHSIG``), so a killed benchmark leaves no orphan workers.
"""

from __future__ import annotations

import asyncio
import functools
import os
import re
import signal
import threading
import time
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, Callable, Sequence

from impactid.util.progress import Progress

_LIMITS: Any = None
CONNECT_TIMEOUT_S = 10.0
"""How long an existing scheduler has to accept the connection and answer who it is."""
SETUP_TIMEOUT_S = 60.0
"""How long connecting the client and preparing every worker may take."""
LOST_SCHEDULER_S = 60.0
"""How long a map waits for a scheduler that stopped answering before it gives up."""
SCHEDULER_ADDRESS = re.compile(r"(tcp|tls)://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})")
CHUNKS_PER_WORKER = 16
"""Dask tasks per worker per map by default: few enough that scheduling stays cheap, enough that the
last ones finish close together."""


class SchedulerError(ValueError):
    """A Dask scheduler that cannot be used: a bad address, no answer in time, not a scheduler (one line)."""


def check_scheduler_address(address: str) -> str:
    """``address`` if it is ``tcp://HOST:PORT`` or ``tls://HOST:PORT`` with a port in 1..65535, else SchedulerError."""
    match = SCHEDULER_ADDRESS.fullmatch(address.strip()) if isinstance(address, str) else None
    if match is None:
        scheme = address.split("://", 1)[0] + "://" if isinstance(address, str) and "://" in address else None
        why = (f"{scheme} is not a network address" if scheme and scheme not in ("tcp://", "tls://")
               else "expected tcp://HOST:PORT or tls://HOST:PORT")
        raise SchedulerError(f"--scheduler {address}: {why} (a Dask scheduler, e.g. tcp://10.0.0.5:8786)")
    if not 1 <= int(match.group(3)) <= 65535:
        raise SchedulerError(f"--scheduler {address}: port {match.group(3)} is not in 1..65535")
    return address.strip()


async def _identity(address: str, timeout: float) -> Any:
    from distributed.comm import connect

    comm = await connect(address, timeout=timeout)
    try:
        await comm.write({"op": "identity", "reply": True})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, timeout: float | None = None) -> dict[str, Any]:
    """Ask the scheduler at ``address`` who it is, within ``timeout`` seconds (default
    :data:`CONNECT_TIMEOUT_S`); its identity, or SchedulerError naming what happened (refused, silent, not Dask)."""
    timeout = CONNECT_TIMEOUT_S if timeout is None else timeout
    address = check_scheduler_address(address)
    _reachable(address, timeout)
    try:
        reply = asyncio.run(asyncio.wait_for(_identity(address, timeout), timeout))
    except (asyncio.TimeoutError, TimeoutError):
        raise SchedulerError(f"--scheduler {address}: no answer within {timeout:g} s (the port accepts connections "
                             "but nothing there speaks Dask)") from None
    except OSError as exc:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({_first_line(exc)})") from None
    except Exception as exc:  # noqa: BLE001 - whatever a garbled answer makes the protocol raise
        raise SchedulerError(f"--scheduler {address}: the answer is not a Dask scheduler's "
                             f"({type(exc).__name__}: {_first_line(exc)})") from None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        kind = reply.get("type") if isinstance(reply, dict) else type(reply).__name__
        raise SchedulerError(f"--scheduler {address}: answered as {kind!r}, not as a Dask scheduler")
    return reply


def _reachable(address: str, timeout: float) -> None:
    """A plain TCP connection to the scheduler's host and port within ``timeout`` (SchedulerError naming why not:
    an unknown host, nothing listening, no route)."""
    import socket

    match = SCHEDULER_ADDRESS.fullmatch(address)
    assert match is not None
    host, port = match.group(2).strip("[]"), int(match.group(3))
    try:
        with socket.create_connection((host, port), timeout=timeout):
            pass
    except socket.gaierror:
        raise SchedulerError(f"--scheduler {address}: unknown host {host!r}") from None
    except ConnectionRefusedError:
        raise SchedulerError(f"--scheduler {address}: nothing listens there (connection refused)") from None
    except (TimeoutError, socket.timeout):
        raise SchedulerError(f"--scheduler {address}: the host does not answer within {timeout:g} s") from None
    except OSError as exc:
        raise SchedulerError(f"--scheduler {address}: cannot connect ({exc.strerror or exc})") from None


def _first_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def within(seconds: float, fn: Callable[[], Any], what: str) -> Any:
    """``fn()`` run in a helper thread, waited for at most ``seconds``; SchedulerError (naming ``what``) when
    it does not return in time.  Its exceptions are raised here."""
    box: dict[str, Any] = {}

    def target() -> None:
        try:
            box["value"] = fn()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            box["error"] = exc

    thread = threading.Thread(target=target, name="impactid-deadline", daemon=True)
    thread.start()
    thread.join(seconds)
    if thread.is_alive():
        raise SchedulerError(f"{what}: no answer within {seconds:g} s")
    if "error" in box:
        raise box["error"]
    return box.get("value")


def worker_init() -> None:
    """Initializer of every local worker process: one BLAS thread, die with the parent."""
    global _LIMITS  # noqa: PLW0603 - the limits object must live as long as the worker process
    try:
        from threadpoolctl import threadpool_limits

        _LIMITS = threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover - threadpoolctl is a dependency
        pass
    parent = os.getppid()
    try:
        import ctypes

        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        libc.prctl(1, signal.SIGTERM)  # PR_SET_PDEATHSIG
    except (OSError, AttributeError):  # pragma: no cover - not Linux
        pass
    if os.getppid() != parent:  # the parent died before prctl took effect
        os._exit(1)


def _run_chunk(fn: Callable[[Any], Any], chunk: Sequence[Any]) -> list[Any]:
    return [fn(item) for item in chunk]


def _timed(fn: Callable[[Any], Any], item: Any) -> tuple[Any, float]:
    """``(fn(item), seconds it took on the worker)``: the executor's overhead is what the wall time adds."""
    t0 = time.perf_counter()
    return fn(item), time.perf_counter() - t0


def _chunks(items: Sequence[Any], size: int) -> list[list[Any]]:
    return [list(items[i:i + size]) for i in range(0, len(items), size)]


class Executor:
    """Maps a picklable function over items, in order (see the module docstring).

    Parameters
    ----------
    kind : str
        ``"local"`` (a process pool, or inline for one worker) or ``"dask"``.
    workers : int
        Local workers, or the size of the Dask LocalCluster started when no scheduler is given.
    scheduler : str or None
        Address of an existing Dask scheduler (``tcp://host:port``).
    chunk : int or None
        Items per Dask task (default: about :data:`CHUNKS_PER_WORKER` tasks per worker per map).
    """

    def __init__(self, kind: str = "local", workers: int = 1, scheduler: str | None = None,
                 chunk: int | None = None) -> None:
        if kind not in ("local", "dask"):
            raise ValueError(f"unknown executor {kind!r}; known: local, dask")
        self.kind = "dask" if scheduler else kind
        self.workers = max(1, int(workers))
        self.scheduler = scheduler
        self.chunk = chunk
        self._pool: ProcessPoolExecutor | None = None
        self._client: Any = None
        self._cluster: Any = None
        self.retried = 0
        self.failed_chunks = 0
        self.lost_workers = 0
        self.scheduling_s = 0.0
        self.busy_s = 0.0
        self.map_wall_s = 0.0
        self.items = 0

    def __enter__(self) -> "Executor":
        if self.kind == "dask":
            try:
                from distributed import Client, LocalCluster
            except ImportError:
                raise ValueError("--executor dask needs the 'distributed' package (pip install 'dask[distributed]')") from None
            if self.scheduler:
                address = self.scheduler
                probe_scheduler(address)  # refused, silent or not Dask: one line, before any work is sent
                try:
                    self._client = within(SETUP_TIMEOUT_S, lambda: Client(address, timeout=f"{CONNECT_TIMEOUT_S:g}s"),
                                          f"--scheduler {address}: connecting")
                except OSError as exc:
                    raise SchedulerError(f"--scheduler {address}: cannot connect ({_first_line(exc)})") from None
            else:
                self._cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=True,
                                             dashboard_address=None, silence_logs=50)
                self._client = Client(self._cluster)
            client = self._client
            within(SETUP_TIMEOUT_S, lambda: client.run(worker_init_dask),
                   f"--scheduler {self.scheduler}: preparing the workers" if self.scheduler else "the Dask workers")
        elif self.workers > 1:
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=worker_init)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None
        if self._client is not None:
            self._client.close()
            self._client = None
        if self._cluster is not None:
            self._cluster.close()
            self._cluster = None

    @property
    def describe(self) -> str:
        """For reports: what ran the tasks."""
        if self.kind == "dask":
            return f"dask ({self.scheduler or f'LocalCluster of {self.workers} workers'})"
        return f"local ({self.workers} worker{'s' if self.workers > 1 else ''})"

    def _chunk_size(self, n_items: int) -> int:
        if self.chunk:
            return max(1, self.chunk)
        return max(1, n_items // (CHUNKS_PER_WORKER * self.workers) or 1) if self.kind == "dask" else 1

    def map(self, fn: Callable[[Any], Any], items: Sequence[Any], label: str = "", progress: bool = True) -> list[Any]:
        """``[fn(x) for x in items]``, computed by the executor, in order; None for items of a failed chunk."""
        items = list(items)
        if not items:
            return []
        bar = Progress(label, len(items), enabled=progress)
        timed = functools.partial(_timed, fn)
        t0 = time.perf_counter()
        try:
            if self.kind == "dask":
                pairs = self._map_dask(timed, items, bar)
            elif self._pool is None:
                pairs = []
                for item in items:
                    pairs.append(timed(item))
                    bar.update()
            else:
                pairs = self._map_pool(timed, items, bar)
        finally:
            bar.close()
        self.map_wall_s += time.perf_counter() - t0
        self.items += len(items)
        self.busy_s += sum(p[1] for p in pairs if p is not None)
        return [None if p is None else p[0] for p in pairs]

    @property
    def overhead(self) -> dict[str, float]:
        """What running through this executor added to the work, over every map so far: per item (s) and as
        a fraction of the mean item's cost (wall x workers - busy time; includes the idle tail of each map)."""
        slots = self.map_wall_s * (self.workers if (self._pool is not None or self.kind == "dask") else 1)
        extra = max(0.0, slots - self.busy_s)
        per_item = extra / self.items if self.items else 0.0
        mean = self.busy_s / self.items if self.items else 0.0
        return {"per_item_s": per_item, "fraction": per_item / mean if mean > 0 else 0.0, "busy_s": self.busy_s,
                "wall_s": self.map_wall_s, "items": float(self.items)}

    def _map_pool(self, fn: Callable[[Any], Any], items: list[Any], bar: Progress) -> list[Any]:
        assert self._pool is not None
        out: list[Any] = []
        try:
            for result in self._pool.map(fn, items, chunksize=self._chunk_size(len(items))):
                out.append(result)
                bar.update()
        except BrokenProcessPool:
            # a worker died (killed, out of memory): rebuild the pool and run what is left once more
            self.retried += 1
            self._pool.shutdown(wait=False, cancel_futures=True)
            self._pool = ProcessPoolExecutor(max_workers=self.workers, initializer=worker_init)
            rest = items[len(out):]
            try:
                for result in self._pool.map(fn, rest, chunksize=1):
                    out.append(result)
                    bar.update()
            except BrokenProcessPool:
                self.failed_chunks += 1
                out.extend([None] * (len(items) - len(out)))
        return out

    def _map_dask(self, fn: Callable[[Any], Any], items: list[Any], bar: Progress) -> list[Any]:
        from distributed import as_completed

        chunks = _chunks(items, self._chunk_size(len(items)))
        client = self._client
        where = f"--scheduler {self.scheduler}" if self.scheduler else "the Dask cluster"
        before = set(within(LOST_SCHEDULER_S, lambda: client.scheduler_info()["workers"], where))
        t0 = time.perf_counter()
        futures = {self._client.submit(_run_chunk, fn, chunk, pure=False): i for i, chunk in enumerate(chunks)}
        self.scheduling_s += time.perf_counter() - t0
        results: list[list[Any] | None] = [None] * len(chunks)
        tried = [False] * len(chunks)
        pending = as_completed(list(futures))
        for future in self._answered(pending, where):
            i = futures.pop(future)
            try:
                results[i] = future.result()
            except Exception:  # noqa: BLE001 - a task error or KilledWorker: retry the chunk once
                if not tried[i]:
                    tried[i] = True
                    self.retried += 1
                    again = self._client.submit(_run_chunk, fn, chunks[i], pure=False)
                    futures[again] = i
                    pending.add(again)
                    continue
                self.failed_chunks += 1
            bar.update(len(chunks[i]))
        # a worker killed mid-map is replaced (new address) and its tasks rerun by the scheduler: count it
        self.lost_workers += len(before - set(within(LOST_SCHEDULER_S, lambda: client.scheduler_info()["workers"], where)))
        out: list[Any] = []
        for i, chunk in enumerate(chunks):
            out.extend(results[i] if results[i] is not None else [None] * len(chunk))
        return out


    def _answered(self, pending: Any, where: str) -> Any:
        """The futures of ``pending`` (a ``distributed.as_completed``) as they finish; SchedulerError when the
        client has lost its scheduler for :data:`LOST_SCHEDULER_S` (a long task alone never times out)."""
        lost_since: float | None = None
        while True:
            batch = pending.next_batch(block=False)
            if batch:
                lost_since = None
                yield from batch
                continue
            if pending.is_empty():
                return
            if self._client.status == "running":
                lost_since = None
            elif lost_since is None:
                lost_since = time.monotonic()
            elif time.monotonic() - lost_since > LOST_SCHEDULER_S:
                raise SchedulerError(f"{where}: lost the scheduler (no connection for {LOST_SCHEDULER_S:g} s)")
            time.sleep(0.05)


def worker_init_dask() -> None:
    """Run on every Dask worker: one BLAS thread."""
    global _LIMITS  # noqa: PLW0603
    try:
        from threadpoolctl import threadpool_limits

        _LIMITS = threadpool_limits(limits=1)
    except ImportError:  # pragma: no cover
        pass
