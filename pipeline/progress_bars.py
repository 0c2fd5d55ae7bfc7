"""Progress output fed by a :class:`pipeline.jobs.Progress`: tqdm bars on a terminal, plain lines otherwise.

A batch run whose stderr goes to a file (a cluster job, ``nohup``) gets one line when a task starts,
one per step message, one at least every ``every_s`` seconds or 10 % of the items (the last item's line is
the end line), and one at its end,
with counts and the ETA: a log that can be read with ``tail``.
"""

from __future__ import annotations

import sys
import time

from .jobs import Progress, Task


def attach_bars(progress: Progress, stream=None) -> None:
    """Draw one tqdm bar per task on ``stream`` (stderr by default) as events arrive."""
    from tqdm import tqdm

    stream = stream or sys.stderr
    if not _is_terminal(stream):
        attach_lines(progress, stream)
        return
    bars: dict[str, tqdm] = {}

    def _listener(event: str, task: Task) -> None:
        if event == "start":
            bars[task.name] = tqdm(total=task.total, desc=f"{task.name:<11}", unit="item", file=stream,
                                   leave=True, dynamic_ncols=True, disable=None)
        bar = bars.get(task.name)
        if bar is None:
            return
        if event == "advance":
            bar.n = task.done + task.failed
            postfix = {"cached": task.cached} if task.cached else {}
            if task.failed:
                postfix["failed"] = task.failed
            bar.set_postfix(postfix, refresh=False)
            bar.refresh()
        elif event == "finish":
            bar.set_postfix_str(task.status, refresh=False)
            bar.close()
            bars.pop(task.name, None)

    progress.subscribe(_listener)


def _is_terminal(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False


def _format(task: Task) -> str:
    parts = [f"{task.done + task.failed}/{task.total} ({100 * task.fraction:.0f} %)",
             f"{time.monotonic() - task.started:.0f} s"]
    if task.cached:
        parts.append(f"{task.cached} cached")
    if task.failed:
        parts.append(f"{task.failed} failed")
    eta = task.eta_s
    if eta is not None:
        parts.append(f"ETA {eta:.0f} s")
    return ", ".join(parts)


def attach_lines(progress: Progress, stream, every_s: float = 30.0) -> None:
    """Plain progress lines on ``stream`` (no carriage returns); see the module docstring."""
    last: dict[str, tuple[float, float]] = {}  # task -> (time, fraction) of its last line

    def _say(text: str) -> None:
        print(f"[{time.strftime('%H:%M:%S')}] {text}", file=stream, flush=True)

    def _listener(event: str, task: Task) -> None:
        now = time.monotonic()
        if event == "start":
            last[task.name] = (now, 0.0)
            _say(f"{task.name}: started, {task.total} item(s)" + (f": {task.message}" if task.message else ""))
        elif event == "message" and task.message:
            _say(f"{task.name}: {task.message}")
        elif event == "advance":
            t, f = last.get(task.name, (0.0, 0.0))
            if task.done + task.failed >= task.total > 0:
                return  # the last item: the finish line that follows says the same
            if now - t >= every_s or task.fraction - f >= 0.1:
                last[task.name] = (now, task.fraction)
                _say(f"{task.name}: {_format(task)}")
        elif event == "finish":
            last.pop(task.name, None)
            _say(f"{task.name}: {task.status} ({_format(task)})")

    progress.subscribe(_listener)
