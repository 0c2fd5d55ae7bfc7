"""Progress reporting, cooperative cancellation and process-group workers.

All plain Python: the batch mode draws :class:`Progress` with tqdm, the GUI
subscribes to the same events. Cancellation is cooperative: long loops call
:meth:`CancelToken.check` between items. External workers start in their own
session (process group) and the whole group is terminated on cancel or
timeout, so a worker's children (e.g. Blender's threads or helpers) go too.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from typing import Callable, Sequence


class Cancelled(Exception):
    """Raised by :meth:`CancelToken.check` once cancellation was requested."""


class CancelToken:
    """A thread-safe cancellation flag, optionally chained to a parent token."""

    def __init__(self, parent: "CancelToken | None" = None):
        self._event = threading.Event()
        self._parent = parent
        self.reason = ""

    def cancel(self, reason: str = "cancelled") -> None:
        """Request cancellation."""
        self.reason = reason
        self._event.set()

    @property
    def cancelled(self) -> bool:
        """True once this token or its parent was cancelled."""
        return self._event.is_set() or (self._parent is not None and self._parent.cancelled)

    def check(self) -> None:
        """Raise :class:`Cancelled` if cancellation was requested."""
        if self.cancelled:
            raise Cancelled(self.reason or (self._parent.reason if self._parent else "cancelled"))

    def wait(self, seconds: float) -> bool:
        """Sleep up to ``seconds``; return True early when cancelled."""
        end = time.monotonic() + seconds
        while not self.cancelled:
            left = end - time.monotonic()
            if left <= 0:
                return False
            self._event.wait(min(left, 0.05))
        return True


@dataclass
class Task:
    """Progress of one unit of work (a stage, or a stage's items)."""

    name: str
    total: int = 1
    done: int = 0
    cached: int = 0
    failed: int = 0
    status: str = "pending"
    started: float = field(default_factory=time.monotonic)
    message: str = ""
    work_total: float = 0.0  # expected work of all items (e.g. pixel-samples), when the stage knows it
    work_done: float = 0.0  # of items computed here (cache hits and failures excluded)
    work_left: float = 0.0  # of items not finished yet

    @property
    def fraction(self) -> float:
        """Share finished, 0..1."""
        return 1.0 if self.total <= 0 else min(1.0, (self.done + self.failed) / self.total)

    @property
    def eta_s(self) -> float | None:
        """Seconds left, extrapolated from items actually computed (cache hits excluded); weighed by
        each item's expected work when the stage gave it (a close-approach frame is many far ones)."""
        computed = self.done - self.cached
        left = self.total - self.done - self.failed
        if computed <= 0 or left <= 0:
            return None
        if self.work_total > 0 and self.work_done > 0:
            return (time.monotonic() - self.started) / self.work_done * max(self.work_left, 0.0)
        return (time.monotonic() - self.started) / computed * left


Listener = Callable[[str, Task], None]


class Progress:
    """Observable progress of a run: tasks plus event callbacks.

    Events passed to listeners: ``"start"``, ``"advance"``, ``"message"``,
    ``"finish"``. Listeners run in the thread that reports; a GUI marshals
    them to its own thread.
    """

    def __init__(self):
        self.tasks: dict[str, Task] = {}
        self._listeners: list[Listener] = []
        self._lock = threading.Lock()

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Add a listener; returns a function that removes it."""
        self._listeners.append(listener)
        return lambda: self._listeners.remove(listener) if listener in self._listeners else None

    def _emit(self, event: str, task: Task) -> None:
        for listener in list(self._listeners):
            listener(event, task)

    def start(self, name: str, total: int = 1, message: str = "") -> Task:
        """Begin a task with ``total`` items."""
        with self._lock:
            task = Task(name, total=total, status="running", message=message)
            self.tasks[name] = task
        self._emit("start", task)
        return task

    def set_work(self, name: str, total: float) -> None:
        """Declare the expected work of task ``name``'s items (their :meth:`advance` calls pass ``work``)."""
        with self._lock:
            task = self.tasks[name]
            task.work_total = task.work_left = float(total)

    def advance(self, name: str, n: int = 1, cached: bool = False, failed: bool = False, message: str = "",
                work: float = 0.0) -> None:
        """Mark ``n`` items of task ``name`` finished (or cached, or failed); ``work``: their expected work."""
        with self._lock:
            task = self.tasks[name]
            task.work_left -= work
            if failed:
                task.failed += n
            else:
                task.done += n
                if cached:
                    task.cached += n
                else:
                    task.work_done += work
            if message:
                task.message = message
        self._emit("advance", task)

    def message(self, name: str, text: str) -> None:
        """Attach a status message to a task."""
        task = self.tasks[name]
        task.message = text
        self._emit("message", task)

    def finish(self, name: str, status: str = "done") -> None:
        """End a task with a status ('done', 'cached', 'failed', 'cancelled')."""
        task = self.tasks[name]
        task.status = status
        self._emit("finish", task)


class ScopedProgress:
    """A view of a :class:`Progress` whose task names carry a prefix (``<run_id>/<stage>``).

    Used when several runs of a study are driven at once (the Dask executor), so their stages appear as
    separate tasks in the bars and the GUI's jobs panel instead of overwriting each other.
    """

    def __init__(self, progress: Progress, prefix: str):
        self.base = progress
        self.prefix = prefix

    def _name(self, name: str) -> str:
        return f"{self.prefix}/{name}"

    def subscribe(self, listener: Listener) -> Callable[[], None]:
        """Listen to the underlying progress (all runs)."""
        return self.base.subscribe(listener)

    def start(self, name: str, total: int = 1, message: str = "") -> Task:
        """Begin the task ``<prefix>/<name>``."""
        return self.base.start(self._name(name), total, message)

    def set_work(self, name: str, total: float) -> None:
        """Declare the expected work of ``<prefix>/<name>``."""
        self.base.set_work(self._name(name), total)

    def advance(self, name: str, n: int = 1, cached: bool = False, failed: bool = False, message: str = "",
                work: float = 0.0) -> None:
        """Advance the task ``<prefix>/<name>``."""
        self.base.advance(self._name(name), n, cached, failed, message, work)

    def message(self, name: str, text: str) -> None:
        """Attach a message to ``<prefix>/<name>``."""
        self.base.message(self._name(name), text)

    def finish(self, name: str, status: str = "done") -> None:
        """End the task ``<prefix>/<name>``."""
        self.base.finish(self._name(name), status)


def _die_with_parent() -> Callable[[], None] | None:
    """A ``preexec_fn`` asking Linux to SIGKILL the child when the thread that started it dies.

    The thread that calls :func:`run_process` waits for its child, so this only fires when that process is
    killed outright (e.g. a lost Dask worker): its Blender worker does not linger as an orphan.
    """
    if not sys.platform.startswith("linux"):
        return None
    try:
        import ctypes

        prctl = ctypes.CDLL(None, use_errno=True).prctl  # resolved before fork
    except (OSError, AttributeError):
        return None
    pr_set_pdeathsig = 1

    def _preexec() -> None:
        prctl(pr_set_pdeathsig, int(signal.SIGKILL))

    return _preexec


@dataclass
class ProcessResult:
    """Outcome of :func:`run_process`."""

    returncode: int
    stdout: str
    stderr: str
    seconds: float
    timed_out: bool = False
    cancelled: bool = False


def kill_group(proc: subprocess.Popen, grace_s: float = 1.0) -> None:
    """SIGTERM the process group of ``proc``, then SIGKILL what is left after ``grace_s``."""
    if proc.poll() is not None:
        return
    try:
        os.killpg(proc.pid, signal.SIGTERM)
    except ProcessLookupError:
        return
    try:
        proc.wait(timeout=grace_s)
    except subprocess.TimeoutExpired:
        pass
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait()


def run_process(
    cmd: Sequence[str],
    *,
    token: CancelToken | None = None,
    timeout_s: float | None = None,
    cwd: str | os.PathLike | None = None,
    env: dict | None = None,
    on_line: Callable[[str], None] | None = None,
    idle_timeout_s: Callable[[], float] | None = None,
) -> ProcessResult:
    """Run a worker in its own process group, killable by ``token``, ``timeout_s`` or ``idle_timeout_s``.

    Parameters
    ----------
    cmd : sequence of str
        Command line.
    token : CancelToken, optional
        Checked every 50 ms; when cancelled the whole group is terminated.
    timeout_s : float, optional
        Wall-clock limit; the group is terminated when exceeded.
    on_line : callable, optional
        Called with each stdout line as it arrives (e.g. per-frame progress).
    idle_timeout_s : callable, optional
        Heartbeat limit: the group is terminated when no stdout line arrived for longer than what this
        returns (asked at every check, so the limit can follow the work in progress).

    Returns
    -------
    ProcessResult
    """
    start = time.monotonic()
    proc = subprocess.Popen(
        list(cmd), cwd=cwd, env=env, stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True,
        preexec_fn=_die_with_parent(),
    )
    out_lines: list[str] = []
    err_chunks: list[str] = []
    last_line = [start]

    def _read_out():
        for line in proc.stdout:
            last_line[0] = time.monotonic()
            out_lines.append(line)
            if on_line is not None:
                on_line(line.rstrip("\n"))

    def _read_err():
        err_chunks.append(proc.stderr.read())

    readers = [threading.Thread(target=_read_out, daemon=True), threading.Thread(target=_read_err, daemon=True)]
    for reader in readers:
        reader.start()
    timed_out = cancelled = False
    try:
        while proc.poll() is None:
            if token is not None and token.cancelled:
                cancelled = True
                break
            if timeout_s is not None and time.monotonic() - start > timeout_s:
                timed_out = True
                break
            if idle_timeout_s is not None and time.monotonic() - last_line[0] > idle_timeout_s():
                timed_out = True
                break
            time.sleep(0.05)
    finally:
        if proc.poll() is None:
            kill_group(proc)
    for reader in readers:
        reader.join(timeout=2.0)
    return ProcessResult(proc.returncode, "".join(out_lines), "".join(err_chunks), time.monotonic() - start, timed_out, cancelled)
