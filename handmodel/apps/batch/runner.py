"""Running subject jobs: in-process, in a process pool or on a Dask cluster, with single-
threaded BLAS in the workers and Ctrl-C / SIGTERM turned into one clean interruption."""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

from ...errors import DependencyError, HandModelError
from .spec import _BLAS_ENV
from .subject import SubjectJob, SubjectOutcome, _one_line, run_subject


# ---------------------------------------------------------------------------- executors
def _ignore_sigint() -> None:  # pool workers: the parent handles Ctrl-C and stops them
    signal.signal(signal.SIGINT, signal.SIG_IGN)


_PR_SET_PDEATHSIG = 1


def _worker_init(parent: int) -> None:
    """A pool worker: Ctrl-C is the parent's; and the worker dies with its parent (Linux:
    PR_SET_PDEATHSIG), so that a parent killed outright (SIGKILL, the OOM killer) leaves no
    worker running on with PPID 1 and writing into the staging folder."""
    _ignore_sigint()
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the pool's own checks remain
        pass
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


@contextlib.contextmanager
def _single_threaded_blas_env() -> Iterator[None]:
    """Spawned workers start with one BLAS thread each (two on one core only fight)."""
    saved = {k: os.environ.get(k) for k in _BLAS_ENV}
    for k in _BLAS_ENV:
        os.environ.setdefault(k, "1")
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


CONNECT_TIMEOUT_S = 10
"""Seconds to reach a Dask scheduler, the TCP connection and Dask's handshake each."""


def _probe(scheduler: str) -> None:
    """Refuse an address that is no host:port, or where nothing accepts a TCP connection (a
    peer that accepts but is no Dask scheduler is left to Client's timeout)."""
    import socket
    from urllib.parse import urlsplit

    text = scheduler if "://" in scheduler else f"tcp://{scheduler}"
    try:
        parts = urlsplit(text)
        scheme, host, port = parts.scheme, parts.hostname, parts.port
    except ValueError:
        scheme = host = port = None
    if scheme not in ("tcp", "tls") or not host or port is None:
        raise HandModelError(
            f"--scheduler {scheduler!r} is not a Dask scheduler address (tcp://HOST:PORT)"
        )
    try:
        with socket.create_connection((host, port), timeout=CONNECT_TIMEOUT_S):
            pass
    except OSError as exc:
        raise HandModelError(
            f"cannot reach the Dask scheduler at {scheduler} ({exc.strerror or exc})"
        ) from None


def _connect(client_class, scheduler: str):
    """A Client of the scheduler, made in a daemon thread and waited for at most twice
    :data:`CONNECT_TIMEOUT_S`: a peer that accepts the connection but is no Dask scheduler
    (an HTTP server) is not covered by Client's own timeout and would hang the batch."""
    box: dict = {}

    def make() -> None:
        try:
            box["client"] = client_class(scheduler, set_as_default=False,
                                         timeout=CONNECT_TIMEOUT_S)  # fmt: skip
        except BaseException as exc:  # handed to the caller
            box["error"] = exc

    thread = threading.Thread(target=make, name="dask-connect", daemon=True)
    thread.start()
    thread.join(2 * CONNECT_TIMEOUT_S)
    if "error" in box:
        raise box["error"]
    if "client" not in box:
        raise TimeoutError(
            f"no Dask scheduler answered within {2 * CONNECT_TIMEOUT_S} s; is it one?"
        )
    return box["client"]


class _Runner:
    """Runs jobs one at a time in-process, in a process pool, or on a Dask cluster."""

    def __init__(self, workers: int, scheduler: str | None):
        self.workers, self.scheduler = workers, scheduler
        self.client = self.executor = None
        if scheduler is not None:
            try:
                from distributed import Client
            except ImportError:
                raise DependencyError("dask[distributed]", "--scheduler") from None
            _probe(scheduler)  # no Client for an address nothing answers at (its __del__
            # then stalls 60 s and prints a traceback)
            try:
                self.client = _connect(Client, scheduler)
            except (OSError, TimeoutError, ValueError) as exc:
                raise HandModelError(
                    f"cannot reach the Dask scheduler at {scheduler} ({_one_line(exc)})"
                ) from None
            self.executor = self.client.get_executor(pure=False)
        elif workers > 1:
            import multiprocessing
            from concurrent.futures import ProcessPoolExecutor

            self.executor = ProcessPoolExecutor(
                max_workers=workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_worker_init,
                initargs=(os.getpid(),),
            )

    @property
    def description(self) -> str:
        if self.scheduler is not None:
            return f"Dask scheduler {self.scheduler}"
        return "in-process" if self.executor is None else f"process pool of {self.workers}"

    def run(self, jobs: list[SubjectJob]) -> Iterator[SubjectOutcome]:
        """Outcomes in the order they finish."""
        if self.executor is None:
            for job in jobs:
                yield run_subject(job)
            return
        from concurrent.futures import as_completed

        with _single_threaded_blas_env():
            futures = {self.executor.submit(run_subject, job): job for job in jobs}
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                yield fut.result()
            except Exception as exc:  # a worker that died (killed, out of memory)
                error = _one_line(f"worker lost ({type(exc).__name__}: {exc})")
                yield SubjectOutcome(job.spec.subject, "failed", error)

    def close(self, interrupted: bool) -> None:
        """Stop the workers; when interrupted, without waiting for running subjects."""
        if self.executor is not None:
            procs = list((getattr(self.executor, "_processes", None) or {}).values())
            if interrupted and self.client is None:  # a pool's workers stop now
                for proc in procs:
                    proc.terminate()
            if self.client is None:
                self.executor.shutdown(wait=not interrupted, cancel_futures=True)
            else:  # a ClientExecutor cancels what is left when it does not wait
                self.executor.shutdown(wait=not interrupted)
            for proc in procs:
                proc.join(timeout=5)
        if self.client is not None:
            self.client.close()


@contextlib.contextmanager
def _sigterm_as_interrupt() -> Iterator[None]:
    """SIGTERM stops the run like Ctrl-C (in the main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handler(signum, frame):
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, handler)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)
