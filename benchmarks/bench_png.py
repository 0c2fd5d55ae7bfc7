"""Lossless PNG encoders and levels on noisy science frames: CPU seconds per frame against the ratio.

The frames are 2464x2054, 8-bit, from the project's sensor model with the Didymos example's settings
(read noise 5 e-, gain 2 e-/ADU, a lit pixel ~290 e-: the background is read noise of ~2.5 ADU, as in
the real frames, not black) and a lit sphere a third of the width across moving with the frame index. Each encoder is timed on the same frames in one run (CPU seconds of this process; one
thread, so wall = CPU on a quiet machine), its output decoded and compared with the frame (lossless),
and the compressed size summed. Encoders: OpenCV's (libpng + zlib, what ``codec = "png"`` uses),
imagecodecs' libpng and libspng builds, and, as the bound of the deflate step itself, raw deflate of the
same filtered-free bytes by zlib and libdeflate. The table says, for each setting, how much it costs and
how much it buys against the one before.

Usage: ``python benchmarks/bench_png.py [--frames 6] [--out build/bench/png.json]``
"""

from __future__ import annotations

import argparse
import json
import sys
import time
import zlib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
sys.path.insert(0, str(ROOT / "benchmarks"))

from types import SimpleNamespace  # noqa: E402

from pipeline.render.sensor import digitise, noisy_electrons  # noqa: E402

W, H = 2464, 2054
SENSOR = SimpleNamespace(read_noise=5.0, dark_current=0.5, full_well=20000.0, gain=2.0, bias=0.0)  # didymos_flyby


def make_frame(k: int) -> np.ndarray:
    """A noisy 8-bit Didymos-like frame: lit sphere (~290 e- at the brightest) on a read-noise background."""
    rng = np.random.default_rng(k)
    y, x = np.mgrid[0:H, 0:W].astype(np.float32)
    cx, cy, r = W / 2 + (k - 60) * 4.0, H / 2, W / 6
    nz2 = 1 - ((x - cx) ** 2 + (y - cy) ** 2) / r**2
    inside = nz2 > 0
    shade = np.clip(0.5 * np.sqrt(np.clip(nz2, 0, 1)) + 0.4 * (x - cx) / r, 0, None) * inside
    return digitise(noisy_electrons(290.0 * shade, SENSOR, 1e-3, rng), SENSOR, 8)


def encoders():
    import cv2
    import imagecodecs as ic

    def cv2_png(level):
        return lambda f: cv2.imencode(".png", f, [cv2.IMWRITE_PNG_COMPRESSION, level])[1].tobytes()

    def cv2_dec(b):
        return cv2.imdecode(np.frombuffer(b, np.uint8), cv2.IMREAD_UNCHANGED)

    out = [(f"opencv png level {lv}", cv2_png(lv), cv2_dec) for lv in (1, 3, 6, 9)]
    out += [(f"imagecodecs png level {lv}", (lambda lv: lambda f: ic.png_encode(f, level=lv))(lv), ic.png_decode)
            for lv in (1, 6, 9)]
    out += [(f"imagecodecs spng level {lv}", (lambda lv: lambda f: ic.spng_encode(f, level=lv))(lv), ic.spng_decode)
            for lv in (1, 6, 9)]
    shape = {}

    def raw(enc, dec):
        def e(f):
            shape["s"] = f.shape
            return enc(f.tobytes())

        return e, lambda b: np.frombuffer(dec(b), np.uint8).reshape(shape["s"])

    out += [(f"zlib raw level {lv}", *raw((lambda lv: lambda d: zlib.compress(d, lv))(lv), zlib.decompress))
            for lv in (6, 9)]
    out += [(f"libdeflate raw level {lv}", *raw((lambda lv: lambda d: ic.deflate_encode(d, level=lv))(lv),
                                                 ic.deflate_decode)) for lv in (6, 12)]
    return out


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--frames", type=int, default=6)
    parser.add_argument("--out", default=str(ROOT / "build" / "bench" / "png.json"))
    args = parser.parse_args()
    frames = [make_frame(k * 20) for k in range(args.frames)]
    raw_bytes = sum(f.nbytes for f in frames)
    rows = []
    for name, enc, dec in encoders():
        c0 = time.process_time()
        blobs = [enc(f) for f in frames]
        cpu = (time.process_time() - c0) / len(frames)
        lossless = all(np.array_equal(dec(b), f) for b, f in zip(blobs, frames))
        size = sum(len(b) for b in blobs)
        rows.append({"encoder": name, "cpu_s_per_frame": cpu, "ratio": raw_bytes / size, "bytes": size,
                     "lossless": lossless})
    base = next(r for r in rows if r["encoder"] == "opencv png level 6")
    print(f"{args.frames} frames 2464x2054 8-bit, {raw_bytes / 1e6:.1f} MB raw")
    print(f"{'encoder':28} {'CPU s/frame':>12} {'ratio':>7} {'size vs png-6':>14} {'CPU vs png-6':>13} lossless")
    for r in rows:
        r["size_vs_png6"] = r["bytes"] / base["bytes"] - 1.0
        r["cpu_vs_png6"] = r["cpu_s_per_frame"] / base["cpu_s_per_frame"]
        print(f"{r['encoder']:28} {r['cpu_s_per_frame']:12.3f} {r['ratio']:7.3f} {100 * r['size_vs_png6']:+13.2f}% "
              f"{r['cpu_vs_png6']:12.2f}x {r['lossless']}")
    if not all(r["lossless"] for r in rows):
        print("an encoder is not lossless", file=sys.stderr)
        return 3
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({"frames": args.frames, "raw_bytes": raw_bytes, "rows": rows}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
