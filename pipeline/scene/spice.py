"""SPICE kernels (through ``spiceypy``) as the source of a scene's states and attitudes (``scene.kind = 'spice'``).

* Positions and velocities: ``spkezr(target, et, "J2000", "NONE", "SUN")`` (SPK), heliocentric, geometric
  (no light time: the scene is rendered at the instant; the light-time shift of a fly-by image is
  below its pixel at these distances). SPICE's ``J2000`` frame is ICRF-aligned (the NAIF convention).
* Camera attitude: ``pxform("J2000", camera_frame, et)`` (CK + frames kernel + SCLK), the rotation with
  ``v_cam = R v_J2000``, in the camera axes of ``scene.camera_axes``; body attitude likewise with
  ``scene.spice_body_frame`` (PCK, FK or CK), else the ``[body]`` rotation model.
* Time: ET = TDB seconds past J2000 TDB, formed from the epochs' two-part TDB Julian dates (no leap-
  second kernel is needed).
* Kernels: names in the project folder; a meta-kernel's ``KERNELS_TO_LOAD`` (with ``PATH_SYMBOLS`` /
  ``PATH_VALUES``) are resolved against the meta-kernel's own folder and must stay inside the project
  folder (absolute paths and ``..`` are refused), so nothing outside is read or hashed. SPICE's kernel
  pool is global: loads run under one lock and are cleared (``kclear``) afterwards.
"""

from __future__ import annotations

import re
import threading
from pathlib import Path

import numpy as np

J2000_JD = 2451545.0
_LOCK = threading.Lock()
_TEXT_KERNEL = re.compile(r"\\begindata(.*?)(?:\\begintext|\Z)", re.S)


class SpiceSceneError(ValueError):
    """Kernels that cannot be used (one line, names the kernel or the SPICE error)."""


def _inside(base: Path, name: str, root: Path, where: str) -> Path:
    if not name or name.startswith(("/", "\\")) or (len(name) > 1 and name[1] == ":") or ".." in re.split(r"[\\/]", name):
        raise SpiceSceneError(f"{where}: {name!r} is not a file inside the project folder (absolute paths and '..' "
                              "are refused)")
    path = (base / name).resolve()
    if root.resolve() not in path.parents and path != root.resolve():
        raise SpiceSceneError(f"{where}: {name!r} lies outside the project folder")
    if not path.is_file():
        raise SpiceSceneError(f"{where}: {name!r}: no such file")
    return path


def _values(block: str, name: str) -> list[str]:
    match = re.search(rf"\b{name}\s*\+?=\s*\((.*?)\)", block, re.S)
    return re.findall(r"'([^']*)'", match.group(1)) if match else []


def kernel_files(directory, names) -> list[Path]:
    """Every kernel file the scene reads: the named ones, and for a meta-kernel the kernels it lists."""
    root = Path(directory)
    out: list[Path] = []
    for name in names:
        path = _inside(root, name, root, "scene.spice_kernels")
        out.append(path)
        head = path.read_bytes()[:8]
        if not head.startswith(b"KPL/MK"):
            continue
        text = path.read_text("utf-8", errors="replace")
        blocks = "\n".join(_TEXT_KERNEL.findall(text))
        symbols, values = _values(blocks, "PATH_SYMBOLS"), _values(blocks, "PATH_VALUES")
        for entry in _values(blocks, "KERNELS_TO_LOAD"):
            for sym, val in zip(symbols, values):
                entry = entry.replace(f"${sym}", val)
            out.append(_inside(path.parent, entry, root, f"meta-kernel {name}"))
    return out


def spice_states(scene, directory, et: np.ndarray):
    """(sc_r, sc_v, body_r, body_v [SI], R_cam or None, R_body or None) at ET seconds ``et``."""
    import spiceypy
    from spiceypy.utils.exceptions import SpiceyError

    files = kernel_files(directory, scene.spice_kernels)
    binary = [f for f in files if not f.read_bytes()[:8].startswith(b"KPL/MK")]
    with _LOCK:
        spiceypy.kclear()
        try:
            for f in binary:
                spiceypy.furnsh(str(f))
            sc_r, sc_v, body_r, body_v = [], [], [], []
            R_cam = [] if scene.spice_camera_frame else None
            R_body = [] if scene.spice_body_frame else None
            for t in et:
                s, _ = spiceypy.spkezr(scene.spice_sc, float(t), "J2000", "NONE", "SUN")
                b, _ = spiceypy.spkezr(scene.spice_body, float(t), "J2000", "NONE", "SUN")
                sc_r.append(s[:3]), sc_v.append(s[3:]), body_r.append(b[:3]), body_v.append(b[3:])
                if R_cam is not None:
                    R_cam.append(np.array(spiceypy.pxform("J2000", scene.spice_camera_frame, float(t))))
                if R_body is not None:
                    R_body.append(np.array(spiceypy.pxform("J2000", scene.spice_body_frame, float(t))))
        except SpiceyError as exc:
            lines = [ln.strip() for ln in str(exc).splitlines() if ln.strip() and not ln.strip().startswith("=")]
            short = next((ln for ln in lines if ln.startswith("SPICE(")), lines[0] if lines else "SPICE error")
            detail = next((ln for ln in lines if not ln.startswith(("SPICE(", "Toolkit", "spice", "Short", "Long",
                                                                     "Traceback", "Error"))), "")
            raise SpiceSceneError(f"SPICE: {short} {detail}".strip()[:300]) from None
        finally:
            spiceypy.kclear()
    km = 1e3
    return (np.array(sc_r) * km, np.array(sc_v) * km, np.array(body_r) * km, np.array(body_v) * km,
            None if R_cam is None else np.array(R_cam), None if R_body is None else np.array(R_body))


def et_of(jd1, jd2) -> np.ndarray:
    """SPICE ET (TDB seconds past J2000 TDB) of two-part TDB Julian dates."""
    return ((np.asarray(jd1, dtype=np.float64) - J2000_JD) + np.asarray(jd2, dtype=np.float64)) * 86400.0
