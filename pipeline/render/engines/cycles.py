"""The Cycles engine (``render.engine = "cycles"``): Blender path tracing in worker processes.

Frames go to ``python -m pipeline.render.worker`` (:func:`pipeline.render.job.launch_worker`), one worker
per call with the scene and BVH built once for all its frames. A worker that crashes or hangs has its
unfinished frames retried once in a new worker; frames that fail again are reported with the worker's
error while the others go on. "Hangs" is a heartbeat: no frame finished for longer than the frame in
progress should take (:class:`pipeline.render.job.Heartbeat`: pixels x samples x the measured rate, with
a floor), or a fixed ``render.frame_timeout``. Each kill and retry is logged as a warning (shown at the
normal verbosity).
"""

from __future__ import annotations

import logging
from pathlib import Path

from . import ENGINES, RenderEngine

log = logging.getLogger(__name__)


class CyclesEngine(RenderEngine):
    """Physically based frames with Blender Cycles (``bpy`` only in the worker processes)."""

    name = "cycles"
    version = 1
    libraries = ("bpy",)
    noise_check = True

    def note(self, model) -> str:
        return "denoising alters noise statistics" if model.render.denoise else ""

    def render(self, setup, frames, out, token, on_frame, on_fail) -> None:
        from ..job import Heartbeat, launch_worker

        pending = [f["id"] for f in frames]
        specs = {f["id"]: f for f in frames}
        errors: dict[str, str] = {}
        for attempt in (1, 2):
            finished: set[str] = set()
            batch = [{**specs[i], "out": str(out[i])} for i in pending]
            beat = Heartbeat(setup, batch)

            def on_line(line: str) -> None:
                parts = line.split(" ", 2)
                if parts[0] == "FRAME" and len(parts) >= 3 and parts[1] in specs:
                    spec = specs[parts[1]]
                    finished.add(parts[1])
                    beat.finished(parts[1], float(parts[2]))
                    on_frame(parts[1], {"seconds": float(parts[2]), "crop": spec.get("crop"),
                                        "samples": spec["samples"], "zoom": spec.get("zoom"),
                                        "body_centre_px": spec.get("body_centre_px"), "device": setup.device_used})
                elif parts[0] == "ERROR" and len(parts) >= 3:
                    errors[parts[1]] = parts[2]
                elif parts[0] == "NOTE" and len(parts) >= 3 and parts[1] == "device":
                    setup.device_used = parts[2]

            result = launch_worker(setup.job, batch, setup.folder, token, None, on_line, idle_timeout_s=beat.limit_s)
            pending = [i for i in pending if i not in finished]
            if pending:  # the frame it was on goes last in the retry: a frame that hangs again does not hold up the rest
                pending = pending[1:] + pending[:1]
            for i in pending:  # a partial file of an unfinished frame is not reused by the retry
                Path(out[i]).unlink(missing_ok=True)
            token.check()
            if not pending:
                return
            why = (f"killed after {result.seconds:.0f} s: no frame finished in time ({beat.describe()})"
                   if result.timed_out else f"exit code {result.returncode}")
            tail = result.stderr.strip().splitlines()[-1:] if result.stderr.strip() else []
            for i in pending:
                errors.setdefault(i, f"worker {why}" + (f": {tail[0]}" if tail else ""))
            log.warning("render worker %s; %d of %d frames unfinished%s", why, len(pending), len(batch),
                        ", retrying them in a new worker" if attempt == 1 else ", giving up on them")
        for i in pending:
            on_fail(i, f"{errors[i]} (after one retry)")


ENGINES.register(CyclesEngine)
