"""CCSDS Orbit and Attitude Ephemeris Messages (OEM 2.0, CCSDS 502.0-B-3; AEM 1.0, CCSDS 504.0-B-1), KVN text:
read, interpolate, write.

* **OEM**: states (km, km/s) at epochs; ``CENTER_NAME`` must be ``SUN`` (the scene is heliocentric) and
  ``REF_FRAME`` ``ICRF`` (``EME2000`` is read as ICRF, the frame bias of at most 23 mas ignored, and said
  so); ``TIME_SYSTEM`` TDB, TT, TAI or UTC (converted to TDB by astropy). Interpolation: cubic Hermite
  on position and velocity between the two bracketing states (exact for the positions and velocities
  given; no extrapolation outside the file's span).
* **AEM**: ``ATTITUDE_TYPE = QUATERNION``, ``QUATERNION_TYPE`` FIRST (scalar first) or LAST, and
  ``ATTITUDE_DIR`` A2B or B2A. The quaternion's rotation is read as a frame transformation from
  ``REF_FRAME_A`` to ``REF_FRAME_B`` (Orekit's reading: Hipparchus ``Rotation(q0, q1, q2, q3)`` with
  ``applyTo`` mapping A coordinates to B coordinates), i.e. with A2B ``v_B = M(q)^T v_A`` where ``M`` is
  the standard (Hamilton) matrix of q. ``REF_FRAME_A`` must be ICRF (or EME2000, as above); frame B is
  the camera (``scene.camera_axes``) or the body-fixed frame. Interpolation: spherical linear (slerp).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, field

import numpy as np

from .attitude import matrix_from_quaternion, quaternion_from_matrix

DAY_S = 86400.0
_SCALES = {"TDB": "tdb", "TT": "tt", "TAI": "tai", "UTC": "utc"}
_EPOCH = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?$|^\d{4}-\d{3}T\d{2}:\d{2}:\d{2}(\.\d+)?$")


class CcsdsError(ValueError):
    """A CCSDS file that cannot be used as it is (one line, names the file's line)."""


@dataclass
class Ephemeris:
    """States of one object: TDB epochs as two-part JD, heliocentric ICRF positions [m] and velocities [m/s]."""

    jd1: np.ndarray
    jd2: np.ndarray
    r_m: np.ndarray
    v_mps: np.ndarray
    object_name: str = ""
    notes: list[str] = field(default_factory=list)

    def seconds(self, jd1: float, jd2: float) -> np.ndarray:
        """TDB seconds of the epochs from (jd1, jd2)."""
        return ((self.jd1 - jd1) + (self.jd2 - jd2)) * DAY_S


@dataclass
class AttitudeEphemeris:
    """Rotations ``R_B_from_A`` (n, 3, 3) at TDB epochs; frame A is ICRF."""

    jd1: np.ndarray
    jd2: np.ndarray
    quaternions: np.ndarray  # standard quaternions [w, x, y, z] of R_B_from_A (matrix_from_quaternion(q) = R)
    frame_b: str = ""
    notes: list[str] = field(default_factory=list)

    def seconds(self, jd1: float, jd2: float) -> np.ndarray:
        return ((self.jd1 - jd1) + (self.jd2 - jd2)) * DAY_S


def _tdb(epochs: list[str], scale: str, where: str) -> tuple[np.ndarray, np.ndarray]:
    from ..timescales import astropy_time

    time_cls = astropy_time()
    for text in epochs:
        if not _EPOCH.match(text):
            raise CcsdsError(f"{where}: epoch {text!r} is not YYYY-MM-DDThh:mm:ss[.f] (or YYYY-DDDThh:mm:ss)")
    iso = [e if e[4] == "-" and e[7] == "-" else e for e in epochs]
    fmt = "isot" if all(e[7] == "-" for e in iso) else "yday"
    if fmt == "yday":
        iso = [e.replace("-", ":", 1).replace("T", ":", 1) for e in iso]
    t = time_cls(iso, format=fmt, scale=_SCALES[scale], precision=9).tdb
    return np.asarray(t.jd1, dtype=np.float64), np.asarray(t.jd2, dtype=np.float64)


def _blocks(text: str, where: str, data_keys: tuple[str, str] = ("META_START", "META_STOP")):
    """(header dict, [(meta dict, [data line tokens])]) of a KVN message."""
    header: dict[str, str] = {}
    segments: list[tuple[dict, list]] = []
    meta: dict | None = None
    in_meta = skip = False
    for number, raw in enumerate(text.splitlines(), start=1):
        line = raw.strip()
        if not line or line.startswith("COMMENT"):
            continue
        if line == "COVARIANCE_START":  # covariances are not used
            skip = True
            continue
        if line == "COVARIANCE_STOP":
            skip = False
            continue
        if skip or line in ("DATA_START", "DATA_STOP"):
            continue
        if line == data_keys[0]:
            meta, in_meta = {}, True
            segments.append((meta, []))
            continue
        if line == data_keys[1]:
            in_meta = False
            continue
        if "=" in line and (in_meta or meta is None):
            key, _, value = line.partition("=")
            (meta if in_meta else header)[key.strip()] = value.strip()
            continue
        if meta is None or in_meta:
            raise CcsdsError(f"{where}:{number}: unexpected line {line[:40]!r}")
        segments[-1][1].append((number, line.split()))
    if not segments:
        raise CcsdsError(f"{where}: no META_START ... META_STOP block")
    return header, segments


def _frame(meta: dict, key: str, where: str, notes: list[str]) -> None:
    frame = meta.get(key, "").upper()
    if frame == "EME2000":
        notes.append(f"{where}: {key} = EME2000 read as ICRF (frame bias <= 23 mas ignored)")
    elif frame != "ICRF":
        raise CcsdsError(f"{where}: {key} = {frame or 'missing'}: expected ICRF (or EME2000)")


def _scale(meta: dict, where: str) -> str:
    scale = meta.get("TIME_SYSTEM", "").upper()
    if scale not in _SCALES:
        raise CcsdsError(f"{where}: TIME_SYSTEM = {scale or 'missing'}: expected one of {', '.join(_SCALES)}")
    return scale


def parse_oem(text: str, where: str = "OEM") -> Ephemeris:
    """Read an OEM (KVN): every segment's states, in time order, heliocentric ICRF SI."""
    header, segments = _blocks(text, where)
    if not header.get("CCSDS_OEM_VERS"):
        raise CcsdsError(f"{where}: no CCSDS_OEM_VERS line (not an OEM)")
    notes: list[str] = []
    jd1, jd2, rs, vs, names = [], [], [], [], set()
    for meta, lines in segments:
        if meta.get("CENTER_NAME", "").upper() != "SUN":
            raise CcsdsError(f"{where}: CENTER_NAME = {meta.get('CENTER_NAME', 'missing')}: expected SUN "
                             "(heliocentric states)")
        _frame(meta, "REF_FRAME", where, notes)
        scale = _scale(meta, where)
        names.add(meta.get("OBJECT_NAME", ""))
        epochs, r, v = [], [], []
        for number, tokens in lines:
            if len(tokens) not in (7, 10):
                raise CcsdsError(f"{where}:{number}: expected 'epoch x y z vx vy vz' (km, km/s)")
            try:
                values = [float(x) for x in tokens[1:7]]
            except ValueError:
                raise CcsdsError(f"{where}:{number}: not a number in {' '.join(tokens[1:7])!r}") from None
            if not all(math.isfinite(x) for x in values):
                raise CcsdsError(f"{where}:{number}: a state that is not finite")
            epochs.append(tokens[0])
            r.append(values[:3])
            v.append(values[3:])
        if not epochs:
            continue
        a, b = _tdb(epochs, scale, where)
        jd1.append(a), jd2.append(b), rs.append(np.array(r) * 1e3), vs.append(np.array(v) * 1e3)
    if not jd1:
        raise CcsdsError(f"{where}: no states")
    jd1, jd2 = np.concatenate(jd1), np.concatenate(jd2)
    order = np.argsort((jd1 - jd1[0]) + jd2, kind="stable")
    t = ((jd1 - jd1[0]) + (jd2 - jd2[0]))[order] * DAY_S
    if np.any(np.diff(t) <= 0):
        raise CcsdsError(f"{where}: two states at the same epoch")
    return Ephemeris(jd1[order], jd2[order], np.concatenate(rs)[order], np.concatenate(vs)[order],
                     object_name=" / ".join(sorted(n for n in names if n)), notes=notes)


def _bracket(te: np.ndarray, t_s, where: str, what: str) -> tuple[np.ndarray, np.ndarray]:
    """Times ``t_s`` as float64 and the index of the file sample at or before each (clipped to the last interval).

    Raises
    ------
    CcsdsError
        For a time outside the file's span ``te`` (no extrapolation); ``what`` names the samples in the message.
    """
    t = np.asarray(t_s, dtype=np.float64)
    if t.min() < te[0] - 1e-6 or t.max() > te[-1] + 1e-6:
        raise CcsdsError(f"{where}: frames from {t.min():.6g} s to {t.max():.6g} s after scene.epoch lie outside the "
                         f"file's {what} ({te[0]:.6g} s to {te[-1]:.6g} s); no extrapolation")
    return t, np.clip(np.searchsorted(te, t, side="right") - 1, 0, max(te.size - 2, 0))


def interpolate_states(eph: Ephemeris, jd1: float, jd2: float, t_s: np.ndarray, where: str = "OEM"):
    """Positions and velocities at TDB seconds ``t_s`` from (jd1, jd2): cubic Hermite between the bracketing states.

    Raises
    ------
    CcsdsError
        For a time outside the file's span (no extrapolation).
    """
    te = eph.seconds(jd1, jd2)
    t, k = _bracket(te, t_s, where, "states")
    if te.size == 1:
        return np.repeat(eph.r_m, t.size, axis=0), np.repeat(eph.v_mps, t.size, axis=0)
    h = (te[k + 1] - te[k])[:, None]
    s = ((t - te[k])[:, None]) / h
    p0, p1, m0, m1 = eph.r_m[k], eph.r_m[k + 1], eph.v_mps[k] * h, eph.v_mps[k + 1] * h
    h00, h10, h01, h11 = 2 * s**3 - 3 * s**2 + 1, s**3 - 2 * s**2 + s, -2 * s**3 + 3 * s**2, s**3 - s**2
    r = h00 * p0 + h10 * m0 + h01 * p1 + h11 * m1
    d00, d10, d01, d11 = 6 * s**2 - 6 * s, 3 * s**2 - 4 * s + 1, -6 * s**2 + 6 * s, 3 * s**2 - 2 * s
    v = (d00 * p0 + d10 * m0 + d01 * p1 + d11 * m1) / h
    return r, v


def parse_aem(text: str, where: str = "AEM") -> AttitudeEphemeris:
    """Read an AEM (KVN) of quaternions into rotations ICRF -> frame B."""
    header, segments = _blocks(text, where)
    if not header.get("CCSDS_AEM_VERS"):
        raise CcsdsError(f"{where}: no CCSDS_AEM_VERS line (not an AEM)")
    notes: list[str] = []
    jd1, jd2, qs, frames = [], [], [], set()
    for meta, lines in segments:
        if meta.get("ATTITUDE_TYPE", "").upper() != "QUATERNION":
            raise CcsdsError(f"{where}: ATTITUDE_TYPE = {meta.get('ATTITUDE_TYPE', 'missing')}: only QUATERNION is read")
        _frame(meta, "REF_FRAME_A", where, notes)
        frames.add(meta.get("REF_FRAME_B", ""))
        direction = meta.get("ATTITUDE_DIR", "").upper()
        if direction not in ("A2B", "B2A"):
            raise CcsdsError(f"{where}: ATTITUDE_DIR = {direction or 'missing'}: expected A2B or B2A")
        order = meta.get("QUATERNION_TYPE", "").upper()
        if order not in ("FIRST", "LAST"):
            raise CcsdsError(f"{where}: QUATERNION_TYPE = {order or 'missing'}: expected FIRST or LAST")
        scale = _scale(meta, where)
        epochs, q = [], []
        for number, tokens in lines:
            if len(tokens) != 5:
                raise CcsdsError(f"{where}:{number}: expected 'epoch q q q q'")
            try:
                values = np.array([float(x) for x in tokens[1:]])
            except ValueError:
                raise CcsdsError(f"{where}:{number}: not a number in {' '.join(tokens[1:])!r}") from None
            norm = float(np.linalg.norm(values))
            if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
                raise CcsdsError(f"{where}:{number}: |q| = {norm:.6g}, expected a unit quaternion")
            values = values / norm
            if order == "LAST":
                values = np.roll(values, 1)
            # a frame transformation A -> B (Orekit/Hipparchus reading): R_B_from_A = M(q)^T
            R = matrix_from_quaternion(values).T if direction == "A2B" else matrix_from_quaternion(values)
            epochs.append(tokens[0])
            q.append(quaternion_from_matrix(R))
        if epochs:
            a, b = _tdb(epochs, scale, where)
            jd1.append(a), jd2.append(b), qs.append(np.array(q))
    if not jd1:
        raise CcsdsError(f"{where}: no attitudes")
    if len(frames) > 1:
        raise CcsdsError(f"{where}: segments with different REF_FRAME_B ({', '.join(sorted(frames))})")
    jd1, jd2 = np.concatenate(jd1), np.concatenate(jd2)
    order = np.argsort((jd1 - jd1[0]) + jd2, kind="stable")
    return AttitudeEphemeris(jd1[order], jd2[order], np.concatenate(qs)[order], frame_b=frames.pop(), notes=notes)


def interpolate_attitude(att: AttitudeEphemeris, jd1: float, jd2: float, t_s: np.ndarray, where: str = "AEM"):
    """``R_B_from_A`` (n, 3, 3) at TDB seconds ``t_s`` from (jd1, jd2), slerp between the bracketing quaternions."""
    te = att.seconds(jd1, jd2)
    t, k = _bracket(te, t_s, where, "attitudes")
    if te.size == 1:
        return np.repeat(matrix_from_quaternion(att.quaternions), t.size, axis=0)
    s = (t - te[k]) / (te[k + 1] - te[k])
    q0, q1 = att.quaternions[k], att.quaternions[k + 1].copy()
    dot = np.sum(q0 * q1, axis=-1)
    q1[dot < 0] *= -1.0
    dot = np.abs(dot)
    omega = np.arccos(np.clip(dot, -1.0, 1.0))
    small = omega < 1e-9
    so = np.where(small, 1.0, np.sin(omega))
    a = np.where(small, 1.0 - s, np.sin((1.0 - s) * omega) / so)
    b = np.where(small, s, np.sin(s * omega) / so)
    q = a[:, None] * q0 + b[:, None] * q1
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return matrix_from_quaternion(q)


def aem_text(object_name: str, frame_b: str, tdb_isot: list[str], R_b_from_icrf: np.ndarray,
             creation_date: str, originator: str = "SISPO Studio") -> str:
    """AEM 1.0 text (A2B, scalar first, TDB) of rotations ICRF -> ``frame_b``; :func:`parse_aem` reads it back."""
    lines = ["CCSDS_AEM_VERS = 1.0", f"CREATION_DATE = {creation_date}", f"ORIGINATOR = {originator}", "",
             "META_START", f"OBJECT_NAME = {object_name}", "OBJECT_ID = SISPO-SC", "CENTER_NAME = SUN",
             "REF_FRAME_A = ICRF", f"REF_FRAME_B = {frame_b}", "ATTITUDE_DIR = A2B", "TIME_SYSTEM = TDB",
             f"START_TIME = {tdb_isot[0]}", f"STOP_TIME = {tdb_isot[-1]}", "ATTITUDE_TYPE = QUATERNION",
             "QUATERNION_TYPE = FIRST", "META_STOP", ""]
    # A2B frame transformation: R = M(q)^T, so q is the quaternion of R^T
    q = quaternion_from_matrix(np.swapaxes(np.asarray(R_b_from_icrf), -1, -2))
    for epoch, row in zip(tdb_isot, q):
        lines.append(f"{epoch} " + " ".join(f"{x:.15f}" for x in row))
    return "\n".join(lines) + "\n"
