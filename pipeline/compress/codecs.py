"""Codec registry (:data:`CODECS`): every codec declares what it is and round-trips integer frames.

Each :class:`Codec` states whether it is lossless, which bit depths it takes (8 = uint8, 16 = uint16
containers; a 12-bit frame travels in uint16), its level parameter (range, default, meaning) and
whether it can target a bit rate. ``encode(frame, level)`` returns bytes; ``decode(data, shape,
dtype)`` returns the frame. Codecs that cannot carry a depth refuse it with a clear error instead of
truncating it (the predecessor wrapped 16-bit data around). A codec's ``libraries`` are the
distributions whose versions its codestreams depend on (they enter the compress stage's key).
"""

from __future__ import annotations

import bz2
import gzip
import lzma
import tempfile
import zlib
import dataclasses
from dataclasses import dataclass
from pathlib import Path
from typing import Callable

import numpy as np

from ..registry import Registry, UnknownBackend


class CodecError(ValueError):
    """A codec cannot encode this frame, or a codestream cannot be decoded."""


@dataclass(frozen=True)
class Level:
    """The level parameter of a codec."""

    lo: float
    hi: float
    default: float | None
    meaning: str


@dataclass(frozen=True)
class Codec:
    """One codec of the registry."""

    name: str
    lossless: bool
    depths: tuple[int, ...]
    level: Level | None
    rate_target: bool
    encode_fn: Callable
    decode_fn: Callable
    extension: str
    note: str = ""
    lossless_at: float | None = None  # level at which a lossy codec is lossless (e.g. JPEG-LS NEAR = 0)
    libraries: tuple[str, ...] = ()
    version: int = 1

    def is_lossless(self, level: float | None) -> bool:
        """True when this codec at ``level`` reproduces frames bit-exactly."""
        return self.lossless or (self.lossless_at is not None and level == self.lossless_at)

    def check(self, frame: np.ndarray, level: float | None) -> float | None:
        """Validate a frame and level; returns the level to use (default filled in)."""
        depth = 8 if frame.dtype == np.uint8 else 16 if frame.dtype == np.uint16 else None
        if depth is None or frame.ndim != 2:
            raise CodecError(f"{self.name}: expected a 2-D uint8 or uint16 frame, got {frame.dtype} {frame.shape}")
        if depth not in self.depths:
            raise CodecError(f"{self.name}: {depth}-bit frames are not supported (supports "
                             + ", ".join(f"{d}-bit" for d in self.depths) + "); choose another codec")
        if self.level is None:
            return None
        level = self.level.default if level is None else level
        if not self.level.lo <= level <= self.level.hi:
            raise CodecError(f"{self.name}: level {level} outside {self.level.lo:g}..{self.level.hi:g} ({self.level.meaning})")
        return level

    def encode(self, frame: np.ndarray, level: float | None = None) -> bytes:
        """Compressed bytes of ``frame``."""
        level = self.check(frame, level)
        return bytes(self.encode_fn(np.ascontiguousarray(frame), level))

    def decode(self, data: bytes, shape: tuple[int, int], dtype) -> np.ndarray:
        """The frame back from ``data``; raises :class:`CodecError` for corrupt or truncated streams."""
        try:
            out = self.decode_fn(bytes(data), tuple(shape), np.dtype(dtype))
        except CodecError as exc:
            raise CodecError(f"{self.name}: {exc}") from None
        except Exception as exc:  # every decoder raises its own types on corrupt input
            raise CodecError(f"{self.name}: cannot decode ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else 'corrupt'})") from None
        out = np.asarray(out)
        if out.ndim == 3:
            out = out[..., 0]
        if out is None or out.shape != tuple(shape):
            raise CodecError(f"{self.name}: decoded {getattr(out, 'shape', None)} instead of {tuple(shape)} (truncated?)")
        return out.astype(dtype, copy=False)


def _cv2_encode(ext: str, params: Callable[[object, float | None], list]):
    """An OpenCV encoder; ``params(cv2, level)`` gives its flags (OpenCV is imported when it encodes)."""
    def enc(frame, level):
        import cv2

        ok, buf = cv2.imencode(ext, frame, params(cv2, level))
        if not ok:
            raise CodecError(f"OpenCV could not encode {ext}")
        return buf.tobytes()

    return enc


_TRAILERS = {b"\x89PNG": (b"IEND\xaeB`\x82", "PNG without its IEND chunk"),
             b"\xff\xd8": (b"\xff\xd9", "JPEG without its end-of-image marker")}


def _cv2_decode(data, shape, dtype):
    import cv2

    # OpenCV fills truncated PNG/JPEG streams with grey instead of failing: check the trailers first
    for magic, (trailer, what) in _TRAILERS.items():
        if data.startswith(magic) and not data.rstrip(b"\x00").endswith(trailer):
            raise CodecError(f"truncated stream: {what}")
    if data[4:8] == b"jP  " or data.startswith(b"\xff\x4f\xff\x51"):
        if not data.endswith(b"\xff\xd9"):
            raise CodecError("truncated stream: JPEG 2000 without its end-of-codestream marker")
    out = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED)
    if out is None:
        raise CodecError("OpenCV could not decode the stream")
    return out


def _raw(compress: Callable, decompress: Callable):
    """Byte compressors applied to the raw little-endian array."""

    def enc(frame, level):
        return compress(frame.astype(frame.dtype.newbyteorder("<")).tobytes(), level)

    def dec(data, shape, dtype):
        raw = decompress(data)
        if len(raw) != int(np.prod(shape)) * dtype.itemsize:
            raise CodecError(f"decompressed {len(raw)} bytes, expected {int(np.prod(shape)) * dtype.itemsize}")
        return np.frombuffer(raw, dtype=dtype.newbyteorder("<")).reshape(shape)

    return enc, dec


def _exr_encode(frame, level):
    import OpenEXR

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.exr"
        OpenEXR.File({"compression": OpenEXR.ZIP_COMPRESSION, "type": OpenEXR.scanlineimage},
                     {"Y": frame.astype(np.uint32)}).write(str(path))
        return path.read_bytes()


def _exr_decode(data, shape, dtype):
    import OpenEXR

    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "f.exr"
        path.write_bytes(data)
        return np.asarray(OpenEXR.File(str(path)).channels()["Y"].pixels)


def _ic(name: str):
    import imagecodecs

    return getattr(imagecodecs, name)


def _spng_encode(frame, level):
    """Lossless PNG by libspng at zlib ``level`` (0-9)."""
    return bytes(_ic("spng_encode")(np.ascontiguousarray(frame), level=int(6 if level is None else level)))


def _aec_encode(frame, level):
    return _ic("aec_encode")(frame, bitspersample=frame.dtype.itemsize * 8)


def _aec_decode(data, shape, dtype):
    n = int(np.prod(shape))
    raw = _ic("aec_decode")(data, bitspersample=dtype.itemsize * 8, out=2 * n * dtype.itemsize + 64)
    if len(raw) < n * dtype.itemsize:
        raise CodecError(f"decoded {len(raw)} bytes, expected {n * dtype.itemsize} (truncated?)")
    return np.frombuffer(raw, dtype=dtype, count=n).reshape(shape)


def _webp_encode(frame, level):
    rgb = np.dstack([frame] * 3)
    return _ic("webp_encode")(rgb, lossless=True) if level >= 101 else _ic("webp_encode")(rgb, level=level)


def _jxl_encode(frame, level):
    return _ic("jpegxl_encode")(frame, lossless=True) if level == 0 else _ic("jpegxl_encode")(frame, distance=level)


def _lerc_encode(frame, level):
    return _ic("lerc_encode")(frame, level=level)


J2K_MIN_SIZE = 32


def _j2k_encode(frame, x1000) -> bytes:
    """OpenCV JPEG 2000 (X1000 rate scale); frames below OpenJPEG's minimum are edge-padded (cropped on decode)."""
    import cv2

    h, w = frame.shape
    if h < J2K_MIN_SIZE or w < J2K_MIN_SIZE:
        frame = np.pad(frame, ((0, max(0, J2K_MIN_SIZE - h)), (0, max(0, J2K_MIN_SIZE - w))), mode="edge")
    ok, buf = cv2.imencode(".jp2", frame, [cv2.IMWRITE_JPEG2000_COMPRESSION_X1000, int(x1000)])
    if not ok:
        raise CodecError("OpenCV could not encode JPEG 2000")
    return buf.tobytes()


def _j2k_decode(data, shape, dtype):
    """OpenCV JPEG 2000 decode, cropping the edge padding of frames below the minimum size."""
    out = _cv2_decode(data, shape, dtype)
    return out[: shape[0], : shape[1]] if out.ndim == 2 else out


def _j2k_ratio_encode(frame, ratio):
    """JPEG 2000 at the largest X1000 setting whose compression ratio reaches ``ratio`` (bisection)."""
    raw = frame.nbytes
    lo, hi, best = 1, 1000, None
    while lo <= hi:
        mid = (lo + hi) // 2
        data = _j2k_encode(frame, mid)
        if raw / len(data) >= ratio:
            best, lo = data, mid + 1
        else:
            hi = mid - 1
    return best if best is not None else _j2k_encode(frame, 1)


_CV2, _IC, _EXR = ("opencv-contrib-python-headless",), ("imagecodecs",), ("OpenEXR",)
# the distributions each codec's codestreams come from (bz2, gzip, lzma, zlib: Python's own modules)
LIBRARIES = {"png": _IC + _CV2, "tiff_deflate": _CV2, "tiff_lzw": _CV2, "jpeg": _CV2, "jpeg2000": _CV2,
             "jpeg2000_ratio": _CV2, "exr": _EXR, "zstd": _IC, "aec": _IC, "jpegls": _IC, "jpegxl": _IC,
             "webp": _IC, "lerc": _IC}


def _build(registry) -> None:
    b8, b816 = (8,), (8, 16)
    codecs = [
        # libspng (imagecodecs) encodes: its filter choice makes level 6 smaller than libpng's level 9 on noisy
        # frames at 1/6 of the CPU (benchmarks/bench_png.py); any PNG decoder reads it (OpenCV here)
        Codec("png", True, b816, Level(0, 9, 6, "zlib effort"), False, _spng_encode, _cv2_decode, "png",
              version=2),
        Codec("tiff_deflate", True, b816, None, False,
              _cv2_encode(".tiff", lambda cv2, l: [cv2.IMWRITE_TIFF_COMPRESSION, 8]), _cv2_decode, "tif"),
        Codec("tiff_lzw", True, b816, None, False,
              _cv2_encode(".tiff", lambda cv2, l: [cv2.IMWRITE_TIFF_COMPRESSION, 5]), _cv2_decode, "tif"),
        Codec("exr", True, b816, None, False, _exr_encode, _exr_decode, "exr", "OpenEXR ZIP, 32-bit integer channel"),
        Codec("bz2", True, b816, Level(1, 9, 9, "block size x 100 kB"), False,
              *_raw(lambda d, l: bz2.compress(d, int(l)), bz2.decompress), "bz2"),
        Codec("gzip", True, b816, Level(0, 9, 9, "deflate effort"), False,
              *_raw(lambda d, l: gzip.compress(d, int(l), mtime=0), gzip.decompress), "gz"),
        Codec("lzma", True, b816, Level(0, 9, 6, "preset"), False,
              *_raw(lambda d, l: lzma.compress(d, preset=int(l)), lzma.decompress), "xz"),
        Codec("zlib", True, b816, Level(0, 9, 9, "deflate effort"), False,
              *_raw(lambda d, l: zlib.compress(d, int(l)), zlib.decompress), "zz"),
        Codec("zstd", True, b816, Level(1, 22, 19, "zstd level"), False,
              *_raw(lambda d, l: _ic("zstd_encode")(d, level=int(l)), lambda d: _ic("zstd_decode")(d)), "zst"),
        Codec("aec", True, b816, None, False, _aec_encode, _aec_decode, "aec", "CCSDS 121.0 adaptive Rice coding"),
        Codec("jpeg", False, b8, Level(0, 100, 90, "quality"), False,
              _cv2_encode(".jpg", lambda cv2, l: [cv2.IMWRITE_JPEG_QUALITY, int(l)]), _cv2_decode, "jpg"),
        Codec("jpeg2000", False, b816, Level(1, 1000, 1000, "OpenCV X1000 rate scale (1000: lossless, as in the thesis)"),
              False, _j2k_encode, _j2k_decode, "jp2", lossless_at=1000),
        Codec("jpeg2000_ratio", False, b816, Level(1, 1000, 10, "target compression ratio (raw / coded)"), True,
              _j2k_ratio_encode, _j2k_decode, "jp2", "bisection over the X1000 scale"),
        Codec("jpegls", False, b816, Level(0, 255, 0, "NEAR: maximum absolute error (0: lossless)"), False,
              lambda f, l: _ic("jpegls_encode")(f, level=int(l)), lambda d, s, t: _ic("jpegls_decode")(d), "jls",
              lossless_at=0),
        Codec("jpegxl", False, b816, Level(0, 25, 0, "Butteraugli distance (0: lossless)"), False,
              _jxl_encode, lambda d, s, t: _ic("jpegxl_decode")(d), "jxl", lossless_at=0),
        Codec("webp", False, b8, Level(0, 101, 101, "quality (101: lossless)"), False,
              _webp_encode, lambda d, s, t: _ic("webp_decode")(d), "webp", lossless_at=101),
        Codec("lerc", False, b816, Level(0, 1e6, 0, "maximum absolute error (0: lossless)"), False,
              _lerc_encode, lambda d, s, t: _ic("lerc_decode")(d), "lerc", lossless_at=0),
    ]
    for codec in codecs:
        registry.register(dataclasses.replace(codec, libraries=LIBRARIES.get(codec.name, ())))


CODECS: Registry[Codec] = Registry("codec", loader=_build)


def registry() -> dict[str, Codec]:
    """All codecs by name (OpenCV and imagecodecs load when a codec first encodes or decodes)."""
    return {c.name: c for c in CODECS}


def get_codec(name: str) -> Codec:
    """A codec by name, with a clear error listing the known ones."""
    try:
        return CODECS.get(name)
    except UnknownBackend as exc:
        raise CodecError(str(exc)) from None
