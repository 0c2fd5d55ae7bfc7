"""Terminal progress bars (tqdm) fed by a :class:`pipeline.jobs.Progress`."""

from __future__ import annotations

import sys

from .jobs import Progress, Task


def attach_bars(progress: Progress, stream=None) -> None:
    """Draw one tqdm bar per task on ``stream`` (stderr by default) as events arrive."""
    from tqdm import tqdm

    stream = stream or sys.stderr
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
