"""The Dask executor: task units on a Dask cluster (``--executor dask --scheduler ...``).

``local-cluster:N`` starts N single-threaded worker processes on this machine (a laptop
:class:`distributed.LocalCluster`); ``tcp://HOST:PORT`` connects to a running scheduler (a lab server, or
an HPC queue through dask-jobqueue, see ``docs/cluster.md``). The client submits one task per chunk and
one per final step (:mod:`pipeline.executors.tasks`), advances :class:`pipeline.jobs.Progress` as the
futures complete, and cancels them (and, through a :class:`distributed.Event`, the Blender workers they
started) when the run's :class:`pipeline.jobs.CancelToken` is cancelled.

Robustness: a task whose worker is lost is rescheduled by the scheduler (up to its ``allowed-failures``);
a task that raises outside the stage code (e.g. a flaky shared filesystem) is retried ``retries`` times.
Entries are committed by the workers with the cache's atomic rename; a retried chunk reuses the items
its lost attempt had committed. Dask is imported only when this executor is opened.
"""

from __future__ import annotations

import logging
import os
import re
import shutil
import subprocess
import tempfile
import threading
import uuid
from typing import Iterator

from ..jobs import Cancelled
from ..stage import TaskError
from .base import Executor, ExecutorError
from .tasks import TaskSpec, cache_visible, finalize_task, release_task, run_chunk_task

log = logging.getLogger("sispo.executors.dask")

_LOCAL = re.compile(r"^local-cluster(?::(\d+))?$")
_REMOTE = re.compile(r"^(tcp|tls|ws|wss)://[^\s/:]+(:\d+)?$")
POLL_S = 0.25


def parse_scheduler(address: str) -> int | None:
    """Number of workers for ``local-cluster[:N]``, None for a scheduler address.

    Raises
    ------
    ExecutorError
        Neither form.
    """
    local = _LOCAL.match(address)
    if local:
        if local.group(1) is None:
            return _cpus()
        if int(local.group(1)) < 1:
            raise ExecutorError(f"--scheduler = {address!r}: local-cluster needs at least 1 worker")
        return int(local.group(1))
    if _REMOTE.match(address):
        return None
    raise ExecutorError(f"--scheduler = {address!r}: expected tcp://HOST:PORT or local-cluster:N")


LOOPBACK = "127.0.0.1"


def local_security(folder: str):
    """A :class:`distributed.Security` with temporary TLS certificates for a local cluster, or None.

    ``Security.temporary()`` needs the ``cryptography`` package; without it a self-signed certificate
    (EC P-256, valid 2 days, key readable by this user only) is made with the ``openssl`` command into
    ``folder``. Encryption is required on every connection. None when neither is available: the
    cluster then still listens on loopback only (one warning says so).
    """
    import distributed

    try:
        return distributed.Security.temporary()
    except ImportError:
        pass
    openssl = shutil.which("openssl")
    if openssl is None:
        log.warning("local Dask cluster without TLS (neither the cryptography package nor openssl is available); "
                    "it listens on %s only", LOOPBACK)
        return None
    cert, key = os.path.join(folder, "cluster.pem"), os.path.join(folder, "cluster.key")
    old = os.umask(0o077)  # the key is this user's alone
    try:
        done = subprocess.run([openssl, "req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1",
                               "-nodes", "-keyout", key, "-out", cert, "-days", "2", "-subj", "/CN=sispo-local-cluster"],
                              capture_output=True, text=True, timeout=60)
    finally:
        os.umask(old)
    if done.returncode != 0:
        log.warning("local Dask cluster without TLS (openssl could not make a certificate: %s); it listens on %s only",
                    (done.stderr.strip().splitlines() or ["?"])[-1], LOOPBACK)
        return None
    return distributed.Security(tls_ca_file=cert, tls_client_cert=cert, tls_client_key=key,
                                tls_scheduler_cert=cert, tls_scheduler_key=key, tls_worker_cert=cert,
                                tls_worker_key=key, require_encryption=True)


def _cpus() -> int:
    return os.cpu_count() or 1


class DaskExecutor(Executor):
    """Task units on a Dask cluster.

    Parameters
    ----------
    scheduler : str
        ``tcp://HOST:PORT`` (``tls://``, ``ws://`` too) or ``local-cluster:N``.
    retries : int
        Retries of a task that raised outside the stage code.
    connect_timeout_s : float
        How long to wait for the scheduler to answer.
    """

    name = "dask"

    def __init__(self, scheduler: str, retries: int = 2, connect_timeout_s: float = 10.0):
        super().__init__()
        self.scheduler = scheduler
        self.local_workers = parse_scheduler(scheduler)
        self.retries = retries
        self.connect_timeout_s = connect_timeout_s
        self.client = None
        self._cluster = None
        self._cancel_events: dict[int, tuple] = {}  # id(token) -> (token, distributed.Event): one per batch
        self._events_lock = threading.Lock()
        self._checked: set[str] = set()
        self._ran: set[str] = set()
        self._tls_dir = ""

    # -- setup ---------------------------------------------------------------------------------------------
    def open(self) -> "DaskExecutor":
        """Start the local cluster or connect to the scheduler."""
        if self.client is not None:
            return self
        try:
            import distributed
        except ImportError:
            raise ExecutorError("--executor dask needs dask[distributed] (pip install 'sispo-studio[cluster]')") from None
        # Dask logs at INFO by default; keep the batch output to ours unless -v asked for more
        logging.getLogger("distributed").setLevel(max(logging.WARNING, logging.getLogger().getEffectiveLevel()))
        if self.local_workers:
            # loopback only: the scheduler, the workers, their nannies and dashboards listen on 127.0.0.1
            # (never 0.0.0.0, where anyone on the network could submit code), with temporary TLS between them
            self._tls_dir = tempfile.mkdtemp(prefix="sispo-dask-tls-")
            security = local_security(self._tls_dir)
            self._cluster = distributed.LocalCluster(
                n_workers=self.local_workers, threads_per_worker=1, processes=True, host=LOOPBACK,
                protocol="tls://" if security is not None else "tcp://", security=security,
                dashboard_address=f"{LOOPBACK}:0", worker_dashboard_address=f"{LOOPBACK}:0",
                silence_logs=logging.ERROR)
            self.client = distributed.Client(self._cluster, security=security)
        else:
            try:
                self.client = distributed.Client(self.scheduler, timeout=f"{self.connect_timeout_s}s")
            except (OSError, TimeoutError) as exc:
                reason = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
                raise ExecutorError(f"--scheduler {self.scheduler}: no Dask scheduler answered within "
                                    f"{self.connect_timeout_s:g} s ({reason})") from None
        threads = sum(w.get("nthreads", 1) for w in self.client.scheduler_info()["workers"].values())
        self.parallel_runs = max(2, min(32, threads))
        return self

    def _cancel_event(self, token):
        """The Dask event that tells the workers running tasks for ``token`` to stop."""
        import distributed

        with self._events_lock:  # the token is kept with its event, so its id is not reused meanwhile
            if id(token) not in self._cancel_events:
                event = distributed.Event(f"sispo-cancel-{uuid.uuid4().hex}", client=self.client)
                self._cancel_events[id(token)] = (token, event)
            return self._cancel_events[id(token)][1]

    def close(self) -> None:
        """Close the client, and the cluster when this executor started it."""
        client, cluster, self.client, self._cluster = self.client, self._cluster, None, None
        self._cancel_events.clear()
        if client is not None:
            client.close()
        if cluster is not None:
            cluster.close()
        if self._tls_dir:
            shutil.rmtree(self._tls_dir, ignore_errors=True)
            self._tls_dir = ""

    def prepare(self, cache) -> None:
        """Check that every worker sees ``cache`` (it must be on a shared filesystem).

        Raises
        ------
        ExecutorError
            A worker does not see a probe file written into the cache here.
        """
        root = str(cache.root.resolve())
        if root in self._checked:
            return
        probe = f"probe-{uuid.uuid4().hex}"
        path = cache.tmp / probe
        path.write_text("sispo cache probe\n")
        try:
            seen = self.client.run(cache_visible, root, probe)
        finally:
            path.unlink(missing_ok=True)
        blind = sorted(w for w, ok in seen.items() if not ok)
        if blind:
            raise ExecutorError(f"--cache {root}: {len(blind)} of {len(seen)} Dask workers (e.g. {blind[0]}) do not "
                                "see this folder; put the cache on a filesystem shared by this machine and the workers")
        self._checked.add(root)

    def describe(self) -> dict:
        info = self.client.scheduler_info() if self.client is not None else {"workers": {}}
        return {"name": self.name, "scheduler": self.scheduler, "workers": len(info["workers"]),
                "threads": sum(w.get("nthreads", 1) for w in info["workers"].values()), "retries": self.retries}

    # -- tasks ---------------------------------------------------------------------------------------------
    def _spec(self, stage, ctx) -> TaskSpec:
        self.prepare(ctx.cache)
        hosts: dict[str, int] = {}
        for worker in self.client.scheduler_info()["workers"].values():
            hosts[worker.get("host", "")] = hosts.get(worker.get("host", ""), 0) + 1
        project = ctx.project
        self._ran.add(ctx.key)
        return TaskSpec(type(stage), ctx.key, {n: e.key for n, e in ctx.upstream.items()}, project.raw,
                        str(project.path.resolve()) if project.path else None, str(ctx.cache.root.resolve()),
                        dict(ctx.inputs), self._cancel_event(ctx.token).name, hosts)

    def _submit(self, fn, spec: TaskSpec, arg, label: str):
        return self.client.submit(fn, spec, arg, key=f"{label}-{spec.key[:10]}-{uuid.uuid4().hex[:8]}",
                                  retries=self.retries, pure=False)

    def _completed(self, ctx, futures) -> Iterator[tuple[object, object, str]]:
        """Yield ``(future, result, error)`` as futures finish; cancel them all when ``ctx.token`` is."""
        import distributed

        pending = set(futures)
        while pending:
            if ctx.token.cancelled:
                self._cancel_event(ctx.token).set()  # running tasks stop their Blender workers
                self.client.cancel(list(pending))
                raise Cancelled(ctx.token.reason or "cancelled")
            try:
                done, pending = distributed.wait(list(pending), timeout=POLL_S, return_when="FIRST_COMPLETED")
            except TimeoutError:
                continue
            pending = set(pending)
            for future in done:
                if future.status == "finished":
                    yield future, future.result(), ""
                else:
                    exc = future.exception() if future.status == "error" else None
                    why = f"{type(exc).__name__}: {exc}" if exc is not None else f"task {future.status}"
                    yield future, None, why

    def run_chunks(self, stage, ctx, chunks, on_done, on_fail) -> None:
        spec = self._spec(stage, ctx)
        futures = {self._submit(run_chunk_task, spec, chunk, f"{stage.name}-{chunk[0]}"): chunk for chunk in chunks}
        for future, outcome, error in self._completed(ctx, futures):
            for item in futures[future]:
                state, value = outcome.get(item, ["failed", "not reported by the worker"]) if outcome else ["failed", error]
                entry = ctx.cache.get(value) if state == "ok" else None
                if entry is not None:
                    on_done(item, entry)
                elif state == "ok":
                    on_fail(item, f"committed on a worker as {value[:12]} but not visible here: the cache must be shared")
                else:
                    on_fail(item, value)

    def finalize(self, stage, ctx, item_entries):
        spec = self._spec(stage, ctx)
        future = self._submit(finalize_task, spec, {item: e.key for item, e in item_entries.items()}, stage.name)
        for _, outcome, error in self._completed(ctx, {future: None}):
            if error:
                raise TaskError(error)
            if "error" in outcome:
                raise TaskError(outcome["error"], outcome.get("detail", ""))
            entry = ctx.cache.get(outcome["key"])
            if entry is None:
                raise TaskError(f"committed on a worker as {outcome['key'][:12]} but not visible here: "
                                "the cache must be shared")
            return entry
        raise TaskError("the final task returned nothing")

    def release(self, stage, ctx) -> None:
        """Drop the workers' state of this stage run (prepared inputs, loaded arrays)."""
        if ctx.key not in self._ran or self.client is None:
            return
        self._ran.discard(ctx.key)
        try:
            self.client.run(release_task, ctx.key)
        except Exception as exc:  # a worker that went away has nothing to release
            log.debug("release of %s on the workers: %s", ctx.key[:12], exc)
