"""Compression benchmark: one codec pass over 120 full-resolution frames, pooled vs sequential, and
the cost of every codec on one frame. Prints a table and writes JSON.

Frames: 2464x2054 8-bit science frames of a Lambert sphere filling half the width, made with the
project's own sensor model (shot and read noise, 8-bit ADC) so codecs see realistic noise; the body
moves across the frames. Parallel runs use 2 worker threads (the codecs release the GIL) and 2
processes, against a sequential loop in the same run.

Usage: ``python benchmarks/bench_compress.py [--frames 120] [--codec png] [--level 6] [--out ...]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from pathlib import Path
from types import SimpleNamespace

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from pipeline.compress.codecs import get_codec, registry  # noqa: E402
from pipeline.render.sensor import digitise, noisy_electrons  # noqa: E402

W, H = 2464, 2054
SENSOR = SimpleNamespace(read_noise=5.0, dark_current=0.0, full_well=20000.0, gain="auto", bias=2.0)


def make_frame(k: int, frames: int) -> np.ndarray:
    """A noisy 8-bit frame of a lit sphere (radius W/4) whose centre drifts with k."""
    rng = np.random.default_rng(k)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    cx, cy, r = W / 2 + (k - frames / 2) * 2.0, H / 2, W / 4
    nz2 = 1 - ((x - cx) ** 2 + (y - cy) ** 2) / r**2
    inside = nz2 > 0
    nz = np.sqrt(np.clip(nz2, 0, 1))
    shade = np.clip(0.5 * nz + 0.5 * (x - cx) / r * 0.8, 0, None) * inside
    expected = 12000.0 * shade
    return digitise(noisy_electrons(expected, SENSOR, 1e-3, rng), SENSOR, 8)


def _encode(args):
    frame, name, level = args
    return len(get_codec(name).encode(frame, level))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=120)
    parser.add_argument("--codec", default="png")
    parser.add_argument("--level", type=float, default=6)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "compress.json"))
    args = parser.parse_args()
    frames = [make_frame(k, args.frames) for k in range(args.frames)]
    jobs = [(f, args.codec, args.level) for f in frames]
    rows = []
    t = time.perf_counter()
    sizes = [_encode(j) for j in jobs]
    seq = time.perf_counter() - t
    rows.append({"run": f"{args.codec} x {args.frames} frames, sequential", "seconds": seq, "speedup": 1.0})
    for label, pool_cls in (("2 threads", ThreadPoolExecutor), ("2 processes", ProcessPoolExecutor)):
        t = time.perf_counter()
        with pool_cls(max_workers=2) as pool:
            pooled = list(pool.map(_encode, jobs, chunksize=4) if pool_cls is ProcessPoolExecutor else pool.map(_encode, jobs))
        dt = time.perf_counter() - t
        assert pooled == sizes
        rows.append({"run": f"{args.codec} x {args.frames} frames, {label}", "seconds": dt, "speedup": seq / dt})
    frame = frames[len(frames) // 2]
    for name, codec in registry().items():
        if 8 not in codec.depths:
            continue
        level = codec.level.default if codec.level else None
        t = time.perf_counter()
        data = codec.encode(frame, level)
        enc = time.perf_counter() - t
        t = time.perf_counter()
        codec.decode(data, frame.shape, frame.dtype)
        dec = time.perf_counter() - t
        rows.append({"run": f"one frame: {name} @ {level}", "seconds": enc, "decode_s": dec,
                     "ratio": frame.nbytes / len(data)})
    print(f"{'run':<48} {'seconds':>9} {'speed-up':>9} {'ratio':>7} {'decode s':>9}")
    for r in rows:
        speed = f"{r['speedup']:.2f}x" if "speedup" in r else ""
        ratio = f"{r['ratio']:.2f}" if "ratio" in r else ""
        dec = f"{r['decode_s']:.3f}" if "decode_s" in r else ""
        print(f"{r['run']:<48} {r['seconds']:9.3f} {speed:>9} {ratio:>7} {dec:>9}")
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"rows": rows, "frame": [W, H], "frames": args.frames}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
