"""Import of the predecessor's ``definition.json`` (SISPO 0.1.0 and 0.2.0) into a project.

The reading follows what SISPO's code did with each key, version by version (the public repository
SISPO-developers/sispo, tags 0.1.0 and 0.2.0; file:line references below are at those tags):

* **Dates** are TDB: every ``AbsoluteDate`` was built with ``TimeScalesFactory.getTDB()``
  (0.1.0: sim/sim.py:83, sim/cb.py:26; 0.2.0: sim/sim.py:96, sim/cb.py:27).
* **Orbit**: ``a`` in au, angles in degrees, used as elements in ICRF (``FramesFactory.getICRF()``,
  cb.py:27 / cb.py:28) although JPL gives them in the ecliptic; GM of the Sun
  ``IAU_2015_NOMINAL_SUN_GM`` (sim.py:85 / sim.py:98).
* **Rotation**: 0.1.0 reads ``att.rotation_rate`` as a period in s (``2 pi / rotation_rate``,
  sssb.py:59) about ICRF +z from the identity at the orbit epoch (sssb.py:60-62), and handed Blender the
  attitude's VECTOR_OPERATOR axis (sssb.py:58, sim.py:301-303), so the mesh turned the other way
  (retrograde). 0.2.0 multiplies ``rotation_rate`` by 2 pi / 180 (sssb.py:43: a period of
  180 / rotation_rate s), takes the pole from ``RA``/``Dec`` and the meridian from ``ZLRA``
  (``Rotation(ZYZ, FRAME_TRANSFORM, RA, 90 deg - Dec, ZLRA)``, sssb.py:35-51), which in IAU terms is
  W0 = ZLRA - 90 deg at the orbit epoch.
* **Light**: both versions computed the collected light from a hard-coded aperture area
  ``((2 cm)^2 - (1.28 cm)^2) pi / 4 = 1.855 cm^2`` (0.1.0 sc.py:139, 0.2.0 sc.py:154; used in
  compositor.py:286,292 / compositor.py:283,289), whatever ``aperture_d`` said (which set only the PSF
  width, compositor.py:279-281 / sc.py:159-161); every frame was then divided by its maximum
  (compositor.py:349 / compositor.py:334), with Poisson noise of the 1-s photon counts and no read
  noise (``chip_noise`` is read, sc.py:124, and never used).
* **Fly-by**: the spacecraft was put at ``encounter_distance`` along -r (sunny side), +r, or
  ``unit(z - 0.15 r)`` (terminator) from the body at ``encounter_date``, moving at
  ``-relative_velocity`` along the body's velocity (sc.py:34-76 / sc.py:49-91). That offset is not
  perpendicular to the motion, so the true closest approach is nearer and at another time.
* **Sampling**: mode 2 is ``sinh(k u) / sinh(k)`` with ``k = slowmotion_factor`` (cb.py:145-153 /
  cb.py:149-158); this project's ``sinh`` mode has ``cosh(k) = slowmotion_factor``.
* **One-shot** (0.2.0 ``oneshot``): positions ``spacecraft.r``, ``sssb.trj.r`` and the camera's
  ``angleaxis`` (FRAME_TRANSFORM, a camera with +x forward and +z up) are used as given
  (sim.py:287-310, sssb.py:53-58, sc.py:37-41) -> an explicit-state scene.

By default the import reproduces what SISPO simulated (so results can be compared); each reading that
differs from the file's evident intent is a warning, and ``as_intended=True`` reads the intent instead.
Every problem of a file is reported at once (:class:`LegacyError` lists them).
"""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np

from .io import Project, project_from_raw
from .schema import SCHEMA_VERSION
from .validate import ProjectError

VERSIONS = ("0.1.0", "0.2.0")
AU_M = 149_597_870_700.0  # IAU 2012 astronomical unit, as Orekit's IAU_2012_ASTRONOMICAL_UNIT
SUN_GM_IAU2015 = "1.3271244e20 m3/s2"  # Orekit Constants.IAU_2015_NOMINAL_SUN_GM
# 0.1.0 sc.py:139, 0.2.0 sc.py:154: the collecting area SISPO used whatever aperture_d said
HARD_CODED_AREA_CM2 = ((2.0**2) - (1.28**2)) * math.pi / 4.0
HARD_CODED_EQUIVALENT_D_CM = math.sqrt(4.0 * HARD_CODED_AREA_CM2 / math.pi)
SISPO_DLMULT = 2.0  # compositor.py:168 (0.1.0), sc.py:155 (0.2.0): the PSF width factor
NO_ROTATION_PERIOD = "1e15 s"

_LINES = {  # where each reading comes from, per version (file:line at the tag)
    "tdb": {"0.1.0": "sim/sim.py:83, sim/cb.py:26", "0.2.0": "sim/sim.py:96, sim/cb.py:27"},
    "icrf": {"0.1.0": "sim/cb.py:27, sim/sssb.py:46-55", "0.2.0": "sim/cb.py:28, sim/sssb.py:61-70"},
    "area": {"0.1.0": "sim/sc.py:139, compositor.py:286,292", "0.2.0": "sim/sc.py:154, compositor.py:283,289"},
    "flyby": {"0.1.0": "sim/sc.py:34-76", "0.2.0": "sim/sc.py:49-91"},
    "sinh": {"0.1.0": "sim/cb.py:145-153", "0.2.0": "sim/cb.py:149-158"},
    "squared": {"0.1.0": "sim/render.py:130", "0.2.0": "sim/render.py:135"},
    "exposure": {"0.1.0": "sim/render.py:221-224", "0.2.0": "sim/render.py:227-230"},
    "track": {"0.1.0": "sim/render.py:289-295", "0.2.0": "sim/render.py:311-317"},
    "normalise": {"0.1.0": "sim/compositor.py:349", "0.2.0": "sim/compositor.py:334"},
    "point": {"0.1.0": "sim/compositor.py:304-313", "0.2.0": "sim/compositor.py:301-303"},
    "albedo": {"0.1.0": "sim/compositor.py:332", "0.2.0": "sim/compositor.py:319"},
    "psf": {"0.1.0": "sim/compositor.py:279-281", "0.2.0": "sim/sc.py:159-161"},
}

# keys each version's code accepted (Environment(**simulation) raised TypeError for any other:
# 0.1.0 sim.py:44-66, 0.2.0 sim.py:51-76)
_TOP = {"0.1.0": {"name", "res_dir", "flags", "simulation", "compression", "reconstruction"},
        "0.2.0": {"name", "res_dir", "options", "plugins", "orekit_path", "simulation", "compression",
                  "reconstruction"}}
_SIM = {"res_dir", "starcat_dir", "instrument", "with_infobox", "with_clipping", "sssb", "sun", "lightref",
        "encounter_date", "duration", "frames", "encounter_distance", "relative_velocity", "with_sunnyside",
        "with_terminator", "timesampler_mode", "slowmotion_factor", "exposure", "samples", "device", "tile_size"}
_SIM_020 = {"oneshot", "spacecraft", "brdf_params"}
_SSSB = {"0.1.0": {"trj", "att", "model", "albedo", "max_dim"},
         "0.2.0": {"trj", "att", "model", "albedo", "max_dim", "coma", "brdf_params"}}
_INSTRUMENT = {"res", "pix_l", "pix_a", "focal_l", "aperture_d", "wavelength", "chip_noise", "quantum_eff",
               "color_depth"}
_MARKERS_020 = ("options", "plugins", "orekit_path")
_CODECS = {"png": "png", "jpeg": "jpeg", "jpg": "jpeg", "jpeg2000": "jpeg2000", "jp2": "jpeg2000",
           "tiff": "tiff_deflate", "tif": "tiff_deflate", "exr": "exr", "bz2": "bz2", "gzip": "gzip",
           "lzma": "lzma", "zlib": "zlib"}
_MESH_SUFFIXES = (".obj", ".ply", ".stl", ".glb", ".gltf")
# volume-equivalent diameters of the bodies the shipped definitions name (the mesh is not read)
_KNOWN_BODIES = (
    ("didymos", "780 m", "Didymos, Naidu et al. 2020 (Icarus 348, 113777)"),
    ("67p", "3.30 km", "67P/C-G, volume 18.8 km^3, Jorda et al. 2016 (Icarus 277, 257)"),
    ("itokawa", "328 m", "Itokawa, volume 1.84e7 m^3, Fujiwara et al. 2006 (Science 312, 1330)"),
)
_PLUGINS = {"jetcreator": "comet jets and coma (a particle cloud rendered with the body)"}


class LegacyError(ValueError):
    """The definition cannot be converted; ``problems`` lists every reason, each naming its key."""

    def __init__(self, problems: list[str] | str):
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        n = len(self.problems)
        head = "" if n == 1 else f"{n} problems: "
        super().__init__(head + "; ".join(self.problems))


def _short(value, limit: int = 40) -> str:
    text = ascii(value)  # escapes line separators and surrogates: a message stays one printable line
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _printable(text: str) -> str:
    """``text`` with control characters, line separators and lone surrogates escaped: one printable line."""
    return "".join(c if c.isprintable() else ascii(c)[1:-1] for c in text)


class _Reader:
    """Typed access to the parsed JSON that records a problem (and returns None) instead of raising."""

    def __init__(self):
        self.problems: list[str] = []
        self.used: set[str] = set()  # key paths read (converted, checked or warned about)
        self.used_trees: set[str] = set()  # key paths whose whole subtree was taken (warned about as a whole)

    def problem(self, text: str) -> None:
        self.problems.append(_printable(text))

    def touch(self, where: str, key: str, subtree: bool = False) -> str:
        """Record that ``where.key`` was read; returns its path (``definition.`` dropped)."""
        path = f"{where}.{key}".removeprefix("definition.")
        (self.used_trees if subtree else self.used).add(path)
        return path

    def unread(self, data: dict, prefix: str = "") -> list[str]:
        """Leaf key paths of ``data`` that no conversion read: each one would be silently dropped."""
        out = []
        for key, value in data.items():
            path = f"{prefix}{key}"
            if path in self.used_trees:
                continue
            if isinstance(value, dict) and value:
                out += self.unread(value, prefix=f"{path}.")
            elif path not in self.used:
                out.append(path)
        return out

    def obj(self, parent: dict, key: str, where: str, required: bool = True) -> dict | None:
        self.touch(where, key)
        value = parent.get(key)
        if value is None:
            if required:
                self.problem(f"{where}.{key}: required (an object)" if key not in parent
                             else f"{where}.{key} = null: expected an object")
            return None
        if not isinstance(value, dict):
            self.problem(f"{where}.{key} = {_short(value)}: expected an object {{...}}, "
                         f"got {type(value).__name__ if not isinstance(value, list) else 'a list'}")
            return None
        return value

    def num(self, parent: dict, key: str, where: str, *, default=None, required: bool = True, positive=False,
            nonnegative=False, integer=False):
        self.touch(where, key, subtree=True)  # a wrong-typed table's keys are not 'unread'
        if key not in parent:
            if default is not None or not required:
                return default
            self.problem(f"{where}.{key}: required (a number)")
            return None
        if parent[key] is None:  # SISPO had no reading of null here (e.g. a null mode sampled no frames)
            self.problem(f"{where}.{key} = null: expected a number")
            return None
        value = parent[key]
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            self.problem(f"{where}.{key} = {_short(value)}: expected a number")
            return None
        if not math.isfinite(value):
            self.problem(f"{where}.{key} = {value!r}: expected a finite number")
            return None
        if integer and value != int(value):
            self.problem(f"{where}.{key} = {value!r}: expected a whole number")
            return None
        if positive and not value > 0:
            self.problem(f"{where}.{key} = {value!r}: expected a number > 0")
            return None
        if nonnegative and value < 0:
            self.problem(f"{where}.{key} = {value!r}: expected a number >= 0")
            return None
        return int(value) if integer else float(value)

    def flag(self, parent: dict, key: str, where: str, default: bool = False) -> bool | None:
        self.touch(where, key, subtree=True)  # a wrong-typed table's keys are not 'unread'
        value = parent.get(key, default)
        if value is None:
            self.problem(f"{where}.{key} = null: expected true/false or 0/1")
            return None
        if isinstance(value, bool) or (isinstance(value, int) and value in (0, 1)):
            return bool(value)
        self.problem(f"{where}.{key} = {_short(value)}: expected true/false or 0/1")
        return None

    def text(self, parent: dict, key: str, where: str, default: str | None = None) -> str | None:
        self.touch(where, key, subtree=True)  # a wrong-typed table's keys are not 'unread'
        if key in parent and parent[key] is None:
            self.problem(f"{where}.{key} = null: expected a string")
            return None
        value = parent.get(key, default)
        if value is None:
            return default
        if not isinstance(value, str):
            self.problem(f"{where}.{key} = {_short(value)}: expected a string")
            return None
        try:
            value.encode("utf-8")
        except UnicodeEncodeError:
            self.problem(f"{where}.{key} = {_short(value)}: not valid Unicode text (a lone surrogate escape)")
            return None
        if "\x00" in value:
            self.problem(f"{where}.{key}: contains a NUL character")
            return None
        return value

    def strings(self, parent: dict, key: str, where: str) -> list[str]:
        self.touch(where, key, subtree=True)  # a wrong-typed table's keys are not 'unread'
        value = parent.get(key, [])
        if value is None:
            return []
        if not isinstance(value, list):
            self.problem(f"{where}.{key} = {_short(value)}: expected a list of strings")
            return []
        out = []
        for k, item in enumerate(value):
            text = self.text({str(k): item}, str(k), f"{where}.{key}")
            if text is not None:
                out.append(text)
        return out

    def vector(self, parent: dict, key: str, where: str, n: int, required: bool = True) -> list[float] | None:
        self.touch(where, key, subtree=True)  # a wrong-typed table's keys are not 'unread'
        value = parent.get(key)
        if value is None:
            if required:
                self.problem(f"{where}.{key}: required ([{n} numbers])")
            return None
        if not isinstance(value, list) or len(value) != n:
            self.problem(f"{where}.{key} = {_short(value)}: expected a list of {n} numbers")
            return None
        out = [self.num({str(k): x}, str(k), f"{where}.{key}") for k, x in enumerate(value)]
        return None if any(x is None for x in out) else out

    def date(self, parent: dict, key: str, where: str) -> str | None:
        value = self.obj(parent, key, where)
        if value is None:
            return None
        w = f"{where}.{key}"
        parts = [self.num(value, k, w, integer=True) for k in ("year", "month", "day")]
        parts += [self.num(value, k, w, integer=True, default=0) for k in ("hour", "minutes")]
        sec = self.num(value, "seconds", w, default=0.0, nonnegative=True)
        if any(p is None for p in parts) or sec is None:
            return None
        unknown = sorted(set(value) - {"year", "month", "day", "hour", "minutes", "seconds"})
        if unknown:
            self.problem(f"{w}.{unknown[0]}: unknown date field (year, month, day, hour, minutes, seconds)")
            return None
        y, mo, d, h, mi = parts
        if not (1 <= y <= 9999 and 1 <= mo <= 12 and 1 <= d <= 31 and 0 <= h <= 23 and 0 <= mi <= 59 and sec < 60):
            self.problem(f"{w} = {y}-{mo}-{d} {h}:{mi}:{sec:g}: not a valid date")
            return None
        whole = int(sec)
        frac = f"{sec - whole:.9f}"[1:].rstrip("0").rstrip(".")
        # the scale SISPO meant: every AbsoluteDate was built with TimeScalesFactory.getTDB()
        text = f"{y:04d}-{mo:02d}-{d:02d}T{h:02d}:{mi:02d}:{whole:02d}{frac} TDB"
        from ..timescales import parse_epoch

        try:
            parse_epoch(text)
        except Exception:  # astropy/erfa raise several types for impossible dates (e.g. 30 February)
            self.problem(f"{w} = {text}: not a valid date")
            return None
        return text


def detect_version(data: dict) -> tuple[str | None, str]:
    """The SISPO version a definition was written for, from its keys, and why (None: cannot tell)."""
    sim = data.get("simulation") if isinstance(data.get("simulation"), dict) else {}
    sssb = sim.get("sssb") if isinstance(sim.get("sssb"), dict) else {}
    att = sssb.get("att") if isinstance(sssb.get("att"), dict) else {}
    new = [k for k in _MARKERS_020 if k in data] + [f"simulation.{k}" for k in _SIM_020 if k in sim]
    new += [f"simulation.sssb.{k}" for k in ("coma", "brdf_params") if k in sssb]
    new += ["simulation.sssb.att.ZLRA"] if "ZLRA" in att else []
    old = ["flags"] if "flags" in data else []
    if new and old:
        return None, (f"it has keys of SISPO 0.1.0 ({', '.join(old)}) and of 0.2.0 ({', '.join(new)}); "
                      "pass --from-version 0.1.0 or 0.2.0")
    if new:
        return "0.2.0", "keys only SISPO 0.2.0 read: " + ", ".join(new)
    if old:
        return "0.1.0", "key only SISPO 0.1.0 read: flags"
    return None, ("no key tells SISPO 0.1.0 ('flags') from 0.2.0 ('options', 'plugins', ...), and they read "
                  "att.rotation_rate differently; pass --from-version 0.1.0 or 0.2.0")


def _unit(v):
    n = math.sqrt(sum(x * x for x in v))
    return [x / n for x in v]


def _dot(a, b):
    return sum(x * y for x, y in zip(a, b))


def _cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


class _Converter(_Reader):
    def __init__(self, data: dict, version: str, as_intended: bool, base: Path | None):
        super().__init__()
        self.data, self.v, self.intended, self.base = data, version, as_intended, base
        self.warnings: list[str] = []
        self.raw: dict = {"schema_version": SCHEMA_VERSION}
        self.stages_run = {"sim": True, "render": True, "compression": True, "reconstruction": True}
        self.opengl = False

    def warn(self, text: str) -> None:
        self.warnings.append(_printable(text))

    def line(self, what: str) -> str:
        return f"SISPO {self.v} {_LINES[what][self.v]}"

    def section(self, name: str) -> dict:
        return self.raw.setdefault(name, {})

    # --- top level ---------------------------------------------------------------------------
    def convert(self) -> dict:
        d, v = self.data, self.v
        for key in d:
            if key not in _TOP["0.1.0"] | _TOP["0.2.0"]:
                self.touch("definition", key, subtree=True)
                self.problem(f"{key}: unknown key (no SISPO {v} definition has it; no equivalent here)")
        name = self.text(d, "name", "definition", "imported") or "imported"
        self.raw["project"] = {"name": name, "description": f"Imported from a SISPO {v} definition.json"
                               + (" (as intended)" if self.intended else " (as SISPO simulated it)")}
        if "res_dir" in d:
            self.text(d, "res_dir", "definition")
            self.warn("res_dir: ignored; results go to output.dir inside the project folder")
        self._options()
        sim = self.obj(d, "simulation", "definition")
        if sim is not None:
            self._simulation(sim)
        comp = self.obj(d, "compression", "definition", required=False)
        if comp is not None:
            self._compression(comp)
        rec = self.obj(d, "reconstruction", "definition", required=False)
        if rec is not None:
            self._reconstruction(rec)
        slug = re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_")[:64] or "imported"
        self.raw["output"] = {**self.raw.get("output", {}), "dir": f"results/{slug}"}
        self.raw["stars"] = {"enabled": True}
        return self.raw

    def _options(self) -> None:
        d, v = self.data, self.v
        if "flags" in d:
            flags = self.strings(d, "flags", "definition")
            self.warn(f"flags = {flags}: command-line flags of SISPO 0.1.0 (e.g. --profile), not simulation "
                      "inputs; ignored" + ("" if v == "0.1.0" else " (SISPO 0.2.0 did not read 'flags')"))
        if "options" in d:
            opts = self.strings(d, "options", "definition")
            if v == "0.1.0":
                self.warn(f"options = {opts}: SISPO 0.1.0 did not read 'options'; ignored")
            else:
                # sispo.py:40-96 parses them; with none of the --with-* flags SISPO ran simulation + rendering
                # (sispo.py:121-127)
                stages = {k: f"--with-{k.replace('_', '-')}" in opts for k in
                          ("sim", "render", "compression", "reconstruction")}
                if not any(stages.values()):
                    stages.update(sim=True, render=True)
                self.stages_run = stages
                self.opengl = "--opengl" in opts
                ran = [k for k, on in stages.items() if on]
                self.warn(f"options = {opts}: SISPO 0.2.0 ran {', '.join(ran)} only (sispo.py:300-325); "
                          + ("compression and reconstruction are part of every run here"
                             if not stages["reconstruction"] else "every stage runs here"))
                if "--opengl" in opts:
                    self.warn("options: --opengl rendered with SISPO's OpenGL renderer (sim/opengl/rendergl.py), which "
                              "divided every image by its maximum (rendergl.py:350-352); here Cycles renders")
                for o in opts:
                    if o not in ("--with-sim", "--with-render", "--with-compression", "--with-reconstruction",
                                 "--opengl", "--with-plugins", "--profile", "--verbose"):
                        self.warn(f"options: {o!r} has no effect here")
        if "plugins" in d:
            plugins = self.strings(d, "plugins", "definition")
            ran = "--with-plugins" in (self.strings(d, "options", "definition") if "options" in d else [])
            for p in plugins:
                stem = Path(p.replace("\\", "/")).parent.name.lower() or Path(p).stem.lower()
                what = _PLUGINS.get(stem, "an external Python module run as run(settings, env) before rendering")
                self.warn(f"plugins: {p!r} ({what}, loaded by sispo/plugins/plugins.py) is not simulated here"
                          + ("" if ran else "; SISPO ran plugins only with --with-plugins, which 'options' lacks, "
                             "so it did not run for this file either"))
        if "orekit_path" in d:
            self.text(d, "orekit_path", "definition")
            self.warn("orekit_path: Orekit data are not needed (time scales and frames are built in)")

    # --- simulation --------------------------------------------------------------------------
    def _simulation(self, sim: dict) -> None:
        v = self.v
        known = _SIM | (_SIM_020 if v == "0.2.0" else set())
        for key in sim:
            if key not in known:
                self.touch("simulation", key, subtree=True)
                extra = " (a SISPO 0.2.0 key: pass --from-version 0.2.0?)" if key in _SIM_020 else ""
                self.problem(f"simulation.{key}: unknown key; SISPO {v}'s Environment did not take it{extra}")
        oneshot = self.flag(sim, "oneshot", "simulation") if v == "0.2.0" else False
        sssb = self.obj(sim, "sssb", "simulation")
        self._instrument(self.obj(sim, "instrument", "simulation", required=False) or {})
        self._render(sim)
        if sssb is not None:
            self._body(sssb, oneshot)
        if oneshot:
            self._oneshot(sim, sssb)
        else:
            self._flyby(sim, sssb)
        if "res_dir" in sim:
            self.text(sim, "res_dir", "simulation")
            self.warn("simulation.res_dir: ignored; results go to output.dir inside the project folder")

    def _render(self, sim: dict) -> None:
        render = self.section("render")
        samples = self.num(sim, "samples", "simulation", required=False, positive=True, integer=True)
        if samples is not None and self.opengl:
            self.warn(f"simulation.samples = {samples}: antialiasing samples of the OpenGL renderer "
                      "(rendergl.py:386-391); render.samples = 'auto' (chosen from shot noise) instead")
        elif samples is not None:
            render["samples"] = samples * samples
            self.warn(f"simulation.samples = {samples}: Cycles squared it ({self.line('squared')}: "
                      f"use_square_samples), imported as render.samples = {samples * samples} "
                      "(consider 'auto', chosen from shot noise)")
        device = self.text(sim, "device", "simulation")
        if device is not None:
            if device.upper() in ("CPU", "GPU", "AUTO"):
                render["device"] = device.upper()
            else:
                self.problem(f"simulation.device = {_short(device)}: expected 'CPU', 'GPU' or 'AUTO'")
        if "tile_size" in sim:
            self.num(sim, "tile_size", "simulation", positive=True)
            self.warn("simulation.tile_size: ignored; the tile size is Cycles' own choice")
        for key, text in (("starcat_dir", "the star catalogue (UCAC4, or the OpenGL renderer's database) is "
                           "replaced by the bundled Gaia DR3 catalogue"),
                          ("sun", "no Sun mesh is needed (a sun lamp of the true angular size)"),
                          ("lightref", "the calibration disk is replaced by the radiometric model")):
            if key in sim:
                self.touch("simulation", key, subtree=True)
                self.warn(f"simulation.{key}: ignored; {text}")
        if "with_infobox" in sim:
            on = self.flag(sim, "with_infobox", "simulation")
            if on is not None:
                self.section("output")["infobox"] = on
                self.warn(f"simulation.with_infobox = {int(on)}: output.infobox = {str(on).lower()} (the info box goes "
                          "on preview images only, never on science frames)")
        if "with_clipping" in sim:
            self.flag(sim, "with_clipping", "simulation")
            self.warn("simulation.with_clipping: ignored; frames are always quantised to instrument.bit_depth")
        exposure = self.num(sim, "exposure", "simulation", required=False)
        sensor = self.section("sensor")
        sensor["exposure_mode"] = "auto"
        self.section("sampling")["exposure"] = "1 s"
        if exposure:
            self.warn(f"simulation.exposure = {exposure:g}: Blender's view exposure in stops "
                      f"({self.line('exposure')}), not an exposure time; it scaled the raw render before the "
                      "per-frame normalisation; no equivalent, ignored")
        norm = "rendergl.py:350-352" if self.opengl else self.line("normalise")
        self.warn(f"simulation.exposure: SISPO divided every frame by its maximum ({norm}); "
                  "imported as sensor.exposure_mode = 'auto' (peak at 80 % of the full well), sampling.exposure "
                  "= 1 s (SISPO's photon counts were per second) applies only with exposure_mode = 'fixed'")

    def _instrument(self, inst: dict) -> None:
        where, v = "simulation.instrument", self.v
        for key in inst:
            if key not in _INSTRUMENT:
                self.touch(where, key, subtree=True)
                self.problem(f"{where}.{key}: unknown key; SISPO's Instrument did not read it")
        out = self.section("instrument")
        defaults = []  # SISPO's Instrument defaults (sc.py:93-137 / sc.py:108-152)
        if "res" in inst:
            res = self.vector(inst, "res", where, 2)
            if res is not None:
                if all(x == int(x) and x >= 1 for x in res):
                    out["width"], out["height"] = int(res[0]), int(res[1])
                else:
                    self.problem(f"{where}.res = {res!r}: expected [width, height] in whole pixels >= 1")
        else:
            out["width"], out["height"] = 2456, 2054
            defaults.append("res = [2456, 2054]")
        if "pix_a" in inst:
            self.touch(where, "pix_a", subtree=True)
        if "pix_a" in inst and "pix_l" not in inst:
            self.problem(f"{where}.pix_a: a pixel area has no unit SISPO checked; give pix_l (pitch in um)")
        pix = self.num(inst, "pix_l", where, default=3.45, positive=True)
        focal = self.num(inst, "focal_l", where, default=230.0, positive=True)
        d_cm = self.num(inst, "aperture_d", where, default=4.0, positive=True)
        wl = self.num(inst, "wavelength", where, default=550.0, positive=True)
        qe = self.num(inst, "quantum_eff", where, default=0.25, positive=True)
        depth = self.num(inst, "color_depth", where, default=12, positive=True, integer=True)
        noise = self.num(inst, "chip_noise", where, default=10.0, nonnegative=True)
        for key, text in (("pix_l", "pix_l = 3.45 um"), ("focal_l", "focal_l = 230 mm"), ("aperture_d", "aperture_d = 4 cm"),
                          ("wavelength", "wavelength = 550 nm"), ("quantum_eff", "quantum_eff = 0.25"),
                          ("color_depth", "color_depth = 12")):
            if key not in inst:
                defaults.append(text)
        if defaults:
            self.warn(f"{where}: missing keys take SISPO's defaults: " + ", ".join(defaults))
        if None in (pix, focal, d_cm, wl, qe, depth, noise):
            return
        out.update(pixel_pitch=f"{pix!r} um", focal_length=f"{focal!r} mm", wavelength=f"{wl!r} nm")
        if qe > 1:
            self.problem(f"{where}.quantum_eff = {qe!r}: expected a fraction <= 1")
        else:
            out["quantum_efficiency"] = qe
        out["bit_depth"] = depth
        sensor = self.section("sensor")
        if self.opengl:
            out["aperture"] = f"{d_cm!r} cm"
            sensor["read_noise"] = f"{noise!r} e-" if self.intended else "0 e-"
            self.warn(f"{where}.aperture_d = {d_cm:g} cm: the OpenGL renderer computed the flux with its own camera "
                      "model and divided every image by its maximum (rendergl.py:337-352); aperture_d set the PSF "
                      f"(sc.py:159-161): instrument.aperture = {10 * d_cm:g} mm")
            return
        if self.intended:
            out["aperture"] = f"{d_cm!r} cm"
            self.warn(f"{where}.aperture_d = {d_cm:g} cm (diameter): instrument.aperture = {10 * d_cm:g} mm, collecting "
                      f"{math.pi * d_cm**2 / 4:.4g} cm^2 (as intended; SISPO collected {HARD_CODED_AREA_CM2:.4g} cm^2, "
                      f"{self.line('area')})")
            sensor["read_noise"] = f"{noise!r} e-"
        else:
            factor = HARD_CODED_AREA_CM2 / (math.pi * d_cm**2 / 4)
            out["aperture"] = f"{HARD_CODED_EQUIVALENT_D_CM!r} cm"
            sensor["psf_diffraction_factor"] = SISPO_DLMULT * HARD_CODED_EQUIVALENT_D_CM / d_cm
            self.warn(f"{where}.aperture_d = {d_cm:g} cm: SISPO collected light through a hard-coded area "
                      f"((2 cm)^2 - (1.28 cm)^2) pi/4 = {HARD_CODED_AREA_CM2:.4f} cm^2 ({self.line('area')}), "
                      f"{factor:.4g} x the {math.pi * d_cm**2 / 4:.4g} cm^2 of a {d_cm:g} cm aperture; imported as "
                      f"instrument.aperture = {HARD_CODED_EQUIVALENT_D_CM:.5g} cm (that area) with "
                      f"sensor.psf_diffraction_factor = {sensor['psf_diffraction_factor']:.5g} so the PSF stays "
                      f"SISPO's (it used aperture_d); --as-intended: aperture {d_cm:g} cm")
            sensor["read_noise"] = "0 e-"
            sensor["dark_current"] = "0 e-/s"
            self.warn(f"{where}.chip_noise: SISPO read it (default 10) but never applied it: no read or dark noise "
                      "in its frames, only Poisson noise; imported as sensor.read_noise = 0 e-, dark_current = "
                      f"0 e-/s (--as-intended: read_noise = {noise:g} e-)")

    # --- body --------------------------------------------------------------------------------
    def _body(self, sssb: dict, oneshot: bool) -> None:
        where, v = "simulation.sssb", self.v
        for key in sssb:
            if key not in _SSSB[v]:
                self.touch(where, key, subtree=True)
                self.problem(f"{where}.{key}: unknown key for SISPO {v}")
        body = self.section("body")
        model = self.obj(sssb, "model", where, required=False) or {}
        for key in model:
            if key not in ("file", "name"):
                self.touch(f"{where}.model", key, subtree=True)
                self.problem(f"{where}.model.{key}: unknown key (file, name)")
        file = self.text(model, "file", f"{where}.model", "") or ""
        obj_name = self.text(model, "name", f"{where}.model", "") or ""
        body["name"] = obj_name or self.raw["project"]["name"]
        label = (obj_name + " " + Path(file.replace("\\", "/")).name).lower()
        diameter = None
        for needle, size, source in _KNOWN_BODIES:
            if needle in label:
                diameter = size
                self.warn(f"body.diameter: not in definition.json; {size} from the model's name ({source})")
                break
        if diameter is None:
            diameter = "780 m"
            self.warn("body.diameter: not in definition.json; set to 780 m (Didymos, whose orbit the shipped "
                      "definitions use): change it for your body")
        body["diameter"] = diameter
        body["shape"] = "procedural"
        name = Path(file.replace("\\", "/")).name
        suffix = Path(name).suffix.lower()
        if suffix in _MESH_SUFFIXES:
            found = self.base is not None and (self.base / name).is_file()
            if found:
                body.update(shape="file", shape_file=name, shape_unit="m" if "in-m." in name.lower() else "km")
                self.warn(f"{where}.model: mesh '{name}' read with unit {body['shape_unit']} (SISPO's Blender scene "
                          "unit was the km, sim.py positions / 1000): check it")
            else:
                self.warn(f"{where}.model: mesh '{name}' is not beside the definition; a procedural shape of "
                          f"diameter {diameter} is used (copy the mesh beside the project and set body.shape = "
                          f"'file', body.shape_file = '{name}')")
        elif file:
            self.warn(f"{where}.model: Blender file '{name}' (object '{obj_name}') is not read; a procedural shape of "
                      f"diameter {diameter} is used (export the mesh to OBJ and set body.shape = 'file')")
        if "albedo" in sssb:
            albedo = self.num(sssb, "albedo", where, positive=True)
            if albedo is not None:
                if albedo > 1:
                    self.problem(f"{where}.albedo = {albedo!r}: expected a fraction <= 1")
                else:
                    body["albedo"] = albedo
                    self.warn(f"{where}.albedo = {albedo:g}: imported as the geometric albedo (SISPO scaled its "
                              f"calibrated render by it, {self.line('albedo')})")
        else:
            self.warn(f"{where}.albedo: not given; the default geometric albedo {0.15} is used")
        if "max_dim" in sssb:
            self.num(sssb, "max_dim", where, positive=True)
            self.warn(f"{where}.max_dim: ignored; SISPO drew the body as a point source when max_dim (1e6 m / "
                      f"distance)^2 < 0.1 ({self.line('point')}); here a sub-pixel body's flux is integrated")
        brdf = sssb.get("brdf_params", self.data.get("simulation", {}).get("brdf_params"))
        if brdf is not None:
            owner = where if "brdf_params" in sssb else "simulation"
            params = self.obj({"brdf_params": brdf}, "brdf_params", owner)
            self.touch(owner, "brdf_params", subtree=True)
            if params is not None:
                text = ", ".join(f"{k}={params[k]}" for k in params)
                self.warn(f"brdf_params ({text}): Hapke parameters of SISPO's OpenGL renderer; the Hapke law is not "
                          f"available yet, body.reflectance = '{body.get('reflectance', 'lommel_seeliger')}' is used")
                body["reflectance"] = "lommel_seeliger"
        if "coma" in sssb:
            self.obj(sssb, "coma", where)
            self.touch(where, "coma", subtree=True)
            self.warn(f"{where}.coma: the coma/jets (tiles from a JSON file) were drawn by the OpenGL renderer only; "
                      "not simulated here")
        att = self.obj(sssb, "att", where, required=False) or {}
        self._rotation(att, sssb, oneshot)

    def _rotation(self, att: dict, sssb: dict, oneshot: bool) -> None:
        where, v, body = "simulation.sssb.att", self.v, self.section("body")
        allowed = {"rotation_rate"} | ({"RA", "Dec", "ZLRA"} if v == "0.2.0" else {"RA", "Dec"})
        for key in att:
            if key not in allowed:
                self.touch(where, key, subtree=True)
                self.problem(f"{where}.{key}: unknown key for SISPO {v}")
        trj = sssb.get("trj") if isinstance(sssb.get("trj"), dict) else {}
        epoch = self.date(trj, "date", "simulation.sssb.trj") if isinstance(trj.get("date"), dict) else None
        rate = self.num(att, "rotation_rate", where, required=False, nonnegative=True)
        if v == "0.1.0":
            for key in ("RA", "Dec"):
                if key in att:
                    self.num(att, key, where)
                    self.warn(f"{where}.{key}: SISPO 0.1.0 did not read it (its pole was ICRF +z, sssb.py:60-62); "
                              "ignored")
            body["pole_ra"], body["pole_dec"] = "0 deg", "90 deg"
            body["prime_meridian"] = "-90 deg"  # body axes = ICRF axes at the epoch: R3(W + 90 deg) = I
            if epoch:
                body["rotation_epoch"] = epoch
            if rate is None:
                self.problem(f"{where}.rotation_rate: required by SISPO 0.1.0 (sssb.py:59 divided by it)")
                return
            if rate == 0:
                self.problem(f"{where}.rotation_rate = 0: SISPO 0.1.0 divided by it (2 pi / rotation_rate, "
                             "sssb.py:59); expected a period in s")
                return
            if self.intended:
                body["rotation_period"] = f"{rate!r} s"
                self.warn(f"{where}.rotation_rate = {rate:g}: a period in s (sssb.py:59), prograde about ICRF +z "
                          f"(as intended; SISPO's mesh turned the other way)")
            else:
                body["rotation_period"] = f"{-rate!r} s"
                self.warn(f"{where}.rotation_rate = {rate:g}: a period in s (2 pi / rotation_rate, sssb.py:59) about "
                          "ICRF +z from the ICRF axes at the orbit epoch; SISPO handed Blender the attitude's "
                          "VECTOR_OPERATOR axis (sssb.py:58, sim.py:301-303), so the mesh turned retrograde: "
                          f"imported as body.rotation_period = {-rate:g} s, pole (0, 90 deg), W0 = -90 deg at "
                          "the orbit epoch (--as-intended: prograde)")
            return
        ra = self.num(att, "RA", where, default=0.0)
        dec = self.num(att, "Dec", where, default=90.0)
        zlra = self.num(att, "ZLRA", where, default=0.0)
        if None in (ra, dec, zlra):
            return
        if not -90.0 <= dec <= 90.0:
            self.problem(f"{where}.Dec = {dec!r}: expected a declination in [-90, 90] deg")
            return
        self.pole = (ra, dec, zlra - 90.0)
        body["pole_ra"], body["pole_dec"] = f"{ra!r} deg", f"{dec!r} deg"
        body["prime_meridian"] = f"{zlra - 90.0!r} deg"
        if epoch:
            body["rotation_epoch"] = epoch
        self.warn(f"{where}: pole (RA, Dec) = ({ra:g}, {dec:g}) deg, ZLRA = {zlra:g} deg: SISPO 0.2.0's "
                  "Rotation(ZYZ, FRAME_TRANSFORM, RA, 90 deg - Dec, ZLRA) (sssb.py:35-51) is the IAU rotation with "
                  f"W0 = ZLRA - 90 deg = {zlra - 90.0:g} deg at the orbit epoch")
        if oneshot:
            if rate:
                self.warn(f"{where}.rotation_rate = {rate:g}: a one-shot frame is not propagated (sssb.py:53-58); "
                          "the body stays at its epoch attitude")
            return
        if rate is None:
            period = 2.2593 * 3600.0
            body["rotation_period"] = f"{period!r} s"
            self.warn(f"{where}.rotation_rate: missing; SISPO 0.2.0's default 2 pi / (2.2593 h) (sssb.py:45) used")
        elif rate == 0:
            body["rotation_period"] = NO_ROTATION_PERIOD
            self.warn(f"{where}.rotation_rate = 0: no rotation; body.rotation_period = {NO_ROTATION_PERIOD}")
        elif self.intended:
            body["rotation_period"] = f"{360.0 / rate!r} s"
            self.warn(f"{where}.rotation_rate = {rate:g}: read as deg/s (as intended), body.rotation_period = "
                      f"{360.0 / rate:g} s; SISPO 0.2.0 multiplied it by 2 pi/180 (sssb.py:43): {180.0 / rate:g} s")
        else:
            body["rotation_period"] = f"{180.0 / rate!r} s"
            self.warn(f"{where}.rotation_rate = {rate:g}: SISPO 0.2.0 multiplied it by 2 pi / 180 to rad/s "
                      f"(sssb.py:43), a period of 180 / {rate:g} = {180.0 / rate:g} s, imported so; read as "
                      f"deg/s (evidently intended, --as-intended) it is {360.0 / rate:g} s")
        if 180.0 / rate < 60.0 if rate else False:
            self.warn(f"{where}.rotation_rate = {rate:g}: a period under a minute; if this file was written for "
                      "SISPO 0.1.0 (rotation_rate was a period in s), pass --from-version 0.1.0")

    # --- geometry ----------------------------------------------------------------------------
    def _flyby(self, sim: dict, sssb: dict | None) -> None:
        where = "simulation"
        trj = self.obj(sssb, "trj", "simulation.sssb") if sssb is not None else None
        orbit = None
        if trj is not None:
            orbit = self._orbit(trj)
        date = self.date(sim, "encounter_date", where)
        dist = self.num(sim, "encounter_distance", where, positive=True)
        speed = self.num(sim, "relative_velocity", where, positive=True)
        term = self.flag(sim, "with_terminator", where)
        sunny = self.flag(sim, "with_sunnyside", where)
        duration = self.num(sim, "duration", where, positive=True)
        frames = self.num(sim, "frames", where, positive=True, integer=True)
        mode = self.num(sim, "timesampler_mode", where, default=1, integer=True)
        factor = self.num(sim, "slowmotion_factor", where, default=2.0, positive=True)
        if mode not in (None, 1, 2):
            self.problem(f"{where}.timesampler_mode = {mode}: expected 1 (linear) or 2 (sinh)")
            mode = None
        if frames is not None and frames > 100_000:
            self.problem(f"{where}.frames = {frames}: expected at most 100000")
            frames = None
        if None in (date, dist, speed, term, sunny, duration, frames, mode, factor) or orbit is None:
            return
        if frames == 1:
            self.warn(f"{where}.frames = 1: SISPO could not run it (TimeSampler divides by frames - 1, "
                      f"{self.line('sinh')})")
        self.warn(f"{where}.encounter_date and simulation.sssb.trj.date: read as TDB, the scale SISPO used for "
                  f"every date ({self.line('tdb')}), not UTC")
        # SISPO's frame times from its encounter_date (TimeSampler)
        n = frames
        u = [(-1.0 + 2.0 * k / (n - 1)) if n > 1 else 0.0 for k in range(n)]
        if mode == 1:
            t_sispo = [0.5 * duration * x for x in u]
        else:
            t_sispo = [0.5 * duration * math.sinh(factor * x) / math.sinh(factor) for x in u]
        # the body's state at encounter_date, in the frame SISPO used for the elements
        from ..scene.geometry import ICRF_FROM_ECLIPTIC
        from ..scene.orbit import state_from_elements
        from ..timescales import parse_epoch

        el = orbit["_si"]
        dt = parse_epoch(date).seconds_since(parse_epoch(orbit["epoch"]))
        try:
            with np.errstate(all="raise"):
                r, vel = state_from_elements(el["a"], el["e"], el["i"], el["omega"], el["Omega"], el["M"], el["mu"], dt)
            r, vel = [float(x) for x in r], [float(x) for x in vel]
            if not all(math.isfinite(x) for x in r + vel) or not any(r) or not any(vel):
                raise FloatingPointError
        except (ValueError, ArithmeticError, FloatingPointError):
            self.problem(f"simulation.sssb.trj: no finite state of the body at encounter_date from these elements")
            return
        if orbit["frame"] == "ecliptic_j2000":
            r = [float(x) for x in ICRF_FROM_ECLIPTIC @ r]
            vel = [float(x) for x in ICRF_FROM_ECLIPTIC @ vel]
        r_hat = _unit(r)
        approach = [-x for x in _unit(vel)]  # sc velocity = body velocity * (|v| - v_rel)/|v| (sc.py)
        if term:
            offset = _unit([-0.15 * r_hat[0], -0.15 * r_hat[1], 1.0 - 0.15 * r_hat[2]])
            side_text = "unit(z_ICRF - 0.15 r)  (with_terminator)"
        elif sunny:
            offset = [-x for x in r_hat]
            side_text = "-r, towards the Sun (with_sunnyside)"
        else:
            offset = r_hat
            side_text = "+r, away from the Sun (with_sunnyside = 0)"
        along = _dot(offset, approach)
        perp = [o - along * a for o, a in zip(offset, approach)]
        perp_norm = math.sqrt(_dot(perp, perp))
        enc = self.section("encounter")
        enc["approach"] = "vector"
        enc["approach_vector"] = approach
        smp = self.section("sampling")
        smp.update(duration=f"{duration!r} s", frames=frames)
        if self.intended or perp_norm < 1e-12:
            enc.update(date=date, distance=f"{dist!r} m", speed=f"{speed!r} m/s",
                       side="with_terminator" if term else "with_sunnyside")
            if not term and not sunny:
                enc.update(side="b_plane_angle", b_plane_angle="180 deg")
            self._sampling(smp, mode, factor, t_sispo, shift=0.0)
            self.warn(f"{where}: fly-by read as intended: closest approach {dist:g} m at encounter_date on the "
                      f"{enc['side']} side; SISPO's offset {side_text} at encounter_date was not perpendicular to the "
                      f"motion ({self.line('flyby')})")
        else:
            t_ca = -dist * along / speed  # closest approach of r(t) = d o + v u t
            sun = [-x for x in r_hat]
            sun_p = _unit([s - _dot(sun, approach) * a for s, a in zip(sun, approach)])
            term_dir = _unit(_cross(approach, sun_p))
            angle = math.degrees(math.atan2(_dot(perp, term_dir), _dot(perp, sun_p)))
            from ..timescales import astropy_time

            time_cls = astropy_time()
            ep = parse_epoch(date)
            from astropy.time import TimeDelta

            try:
                ca = time_cls(ep.jd1, ep.jd2, format="jd", scale="tdb", precision=9) + TimeDelta(t_ca, format="sec")
                ca_text = ca.isot
            except Exception:  # erfa refuses dates beyond its range (an absurd distance or speed)
                self.problem(f"simulation.encounter_distance = {dist:g}, relative_velocity = {speed:g}: the closest "
                             "approach falls outside the dates that can be represented")
                return
            if abs(angle) < 1e-9:  # the sunny side to rounding: say so rather than write 2e-16 deg
                angle = 0.0
            enc.update(date=f"{ca_text} TDB", distance=f"{dist * perp_norm!r} m", speed=f"{speed!r} m/s",
                       side="b_plane_angle", b_plane_angle=f"{angle!r} deg")
            self._sampling(smp, mode, factor, t_sispo, shift=t_ca)
            self.warn(f"{where}: SISPO put the spacecraft {dist:g} m along {side_text} from the body at encounter_date, "
                      f"moving at -relative_velocity along the body's velocity ({self.line('flyby')}); that offset is "
                      f"{math.degrees(math.acos(max(-1.0, min(1.0, perp_norm)))):.3g} deg from perpendicular to the "
                      f"motion, so the closest approach is {dist * perp_norm:.6g} m at encounter_date "
                      f"{t_ca:+.4g} s: imported as that (approach_vector = -body velocity, b_plane_angle = "
                      f"{angle:.4g} deg, frame times as SISPO's); --as-intended: {dist:g} m at encounter_date")
        self.warn(f"{where}.relative_velocity: the spacecraft moves against the body's orbital motion relative to "
                  "it (SISPO's sc velocity = body velocity - relative_velocity along it): encounter.approach = "
                  "'vector' with the body's velocity direction reversed")
        self.warn(f"camera roll: SISPO's cameras tracked the body with Blender's Track To constraint, up = +y toward "
                  f"ICRF +z ({self.line('track')}); here +x is along the relative velocity, so images are rolled")

    def _sampling(self, smp: dict, mode: int, factor: float, t_sispo: list[float], shift: float) -> None:
        if shift == 0.0 and mode == 1:
            smp["mode"] = "linear"
            return
        k_cosh = math.cosh(factor) if factor < 700 else math.inf
        if shift == 0.0 and mode == 2 and k_cosh <= 1e6:
            smp.update(mode="sinh", slowmotion_factor=k_cosh)
            self.warn(f"simulation.slowmotion_factor = {factor:g}: SISPO's mode 2 is sinh(k u)/sinh(k) with k = "
                      f"{factor:g} ({self.line('sinh')}); here cosh(k) = slowmotion_factor: {k_cosh:.6g}")
            return
        smp.update(mode="list", times=[f"{t - shift!r} s" for t in t_sispo])
        self.warn(f"sampling: mode 'list' with SISPO's {len(t_sispo)} frame times (timesampler_mode {mode}) "
                  f"counted from the closest approach ({-shift:+.4g} s from encounter_date)")

    def _orbit(self, trj: dict) -> dict | None:
        where = "simulation.sssb.trj"
        for key in trj:
            if key not in ("a", "e", "i", "omega", "Omega", "M", "P", "date", "r", "v"):
                self.touch(where, key, subtree=True)
                self.problem(f"{where}.{key}: unknown key")
        if "r" in trj:
            self.touch(where, "r", subtree=True)
            self.problem(f"{where}.r: a position without 'simulation.oneshot = true'; SISPO 0.2.0 then used it "
                         "and ignored the elements (sssb.py:53-58): set oneshot")
            return None
        vals = {k: self.num(trj, k, where) for k in ("a", "e", "i", "omega", "Omega", "M")}
        epoch = self.date(trj, "date", where)
        if None in vals.values() or epoch is None:
            return None
        if not 0 <= vals["e"] < 1 or vals["a"] <= 0:
            self.problem(f"{where}: e = {vals['e']!r}, a = {vals['a']!r} au: SISPO's KeplerianOrbit needed an "
                         "ellipse here (0 <= e < 1, a > 0)")
            return None
        frame = "ecliptic_j2000" if self.intended else "icrf"
        out = {"frame": frame, "epoch": epoch, "a": f"{vals['a']!r} au", "e": vals["e"], "mu": SUN_GM_IAU2015}
        for key in ("i", "omega", "Omega", "M"):
            out[key] = f"{vals[key]!r} deg"
        self.raw["orbit"] = out
        if self.intended:
            self.warn(f"{where}: a in au, angles in degrees, read as JPL's ecliptic J2000 elements (as intended); "
                      f"SISPO used them as ICRF elements ({self.line('icrf')}), about 23.4 deg away")
        else:
            self.warn(f"{where}: a in au, angles in degrees, used as ICRF (equatorial) elements as SISPO did "
                      f"({self.line('icrf')}) although JPL gives them in the ecliptic: orbit.frame = 'icrf' "
                      "(--as-intended: 'ecliptic_j2000'); GM of the Sun IAU 2015 nominal")
        if "P" in trj:
            self.num(trj, "P", where)
            self.warn(f"{where}.P: period ignored; it follows from a and GM")
        rad = math.pi / 180.0
        return {**out, "_si": {"a": vals["a"] * AU_M, "e": vals["e"], "i": vals["i"] * rad,
                               "omega": vals["omega"] * rad, "Omega": vals["Omega"] * rad, "M": vals["M"] * rad,
                               "mu": 1.3271244e20}}

    def _oneshot(self, sim: dict, sssb: dict | None) -> None:
        where = "simulation"
        sc = self.obj(sim, "spacecraft", where)
        trj = self.obj(sssb, "trj", "simulation.sssb") if sssb is not None else None
        date = self.date(sim, "encounter_date", where)
        state: dict = {}
        if sc is not None:
            for key in sc:
                if key not in ("r", "v", "angleaxis"):
                    self.touch("simulation.spacecraft", key, subtree=True)
                    self.problem(f"simulation.spacecraft.{key}: unknown key (r, v, angleaxis)")
            r = self.vector(sc, "r", "simulation.spacecraft", 3)
            v = self.vector(sc, "v", "simulation.spacecraft", 3, required=False)
            aa = self.vector(sc, "angleaxis", "simulation.spacecraft", 4, required=False)
            if r is not None:
                state["sc_position"] = [f"{x!r} m" for x in r]
            if v is not None:
                state["sc_velocity"] = [f"{x!r} m/s" for x in v]
            if aa is not None:
                if math.sqrt(sum(x * x for x in aa[1:])) == 0:
                    self.problem("simulation.spacecraft.angleaxis: the axis [x, y, z] is zero")
                else:
                    state["camera_angle_axis"] = [f"{aa[0]!r} rad", *aa[1:]]
            else:
                self.warn("simulation.spacecraft.angleaxis: none; the camera points at the body centre (SISPO's Track "
                          "To constraint did the same, with another roll)")
        if trj is not None:
            for key in trj:
                if key not in ("r", "v", "date", "a", "e", "i", "omega", "Omega", "M", "P"):
                    self.touch("simulation.sssb.trj", key, subtree=True)
                    self.problem(f"simulation.sssb.trj.{key}: unknown key")
            r = self.vector(trj, "r", "simulation.sssb.trj", 3)
            v = self.vector(trj, "v", "simulation.sssb.trj", 3, required=False)
            if r is not None:
                state["body_position"] = [f"{x!r} m" for x in r]
            if v is not None:
                state["body_velocity"] = [f"{x!r} m/s" for x in v]
            elements = [k for k in ("a", "e", "i", "omega", "Omega", "M", "P") if k in trj]
            for k in elements:
                self.touch("simulation.sssb.trj", k, subtree=True)
            if elements:
                self.warn(f"simulation.sssb.trj: {', '.join(elements)} ignored; a one-shot frame uses r as given "
                          "(sssb.py:53-58)")
            body_date = self.date(trj, "date", "simulation.sssb.trj")
            if body_date and date and body_date != date:
                self.warn(f"simulation.sssb.trj.date = {body_date}: the body's state is not propagated to the frame's "
                          f"epoch (sssb.py:53-58); SISPO rendered both positions as given at encounter_date = {date}")
        if date is None or "sc_position" not in state or "body_position" not in state:
            return
        state["epoch"] = date
        pole = getattr(self, "pole", None)
        if pole is not None:
            state.update(body_pole_ra=f"{pole[0]!r} deg", body_pole_dec=f"{pole[1]!r} deg",
                         body_prime_meridian=f"{pole[2]!r} deg")
        self.raw["scene"] = {"kind": "states", "attitude": "camera_to_icrf", "camera_axes": "sispo",
                             "states": [state]}
        self.warn("simulation.oneshot: an explicit-state scene (scene.kind = 'states') with one frame: heliocentric "
                  "ICRF positions spacecraft.r and sssb.trj.r in m (sim.py:287-290), the camera's angleaxis as a "
                  "FRAME_TRANSFORM rotation of a camera with +x forward, +z up (sim.py:291-310): scene.attitude = "
                  "'camera_to_icrf', scene.camera_axes = 'sispo'")
        self.warn(f"simulation.encounter_date: read as TDB ({self.line('tdb')}), the epoch of the frame")
        smp = self.section("sampling")
        smp["frames"] = 1
        unused = [k for k in ("duration", "frames", "encounter_distance", "relative_velocity", "with_terminator",
                              "with_sunnyside", "timesampler_mode", "slowmotion_factor") if k in sim]
        for key in unused:
            self.touch("simulation", key)
            value = sim[key]
            if value is not None and (isinstance(value, bool) or not isinstance(value, (int, float))
                                      or not math.isfinite(value)):
                self.problem(f"simulation.{key} = {_short(value)}: expected a number or null")
        if unused:
            self.warn(f"simulation: {', '.join(unused)} not used by a one-shot frame (SISPO rendered the given "
                      "states, sim.py:359-417)")
        self.raw["reconstruction"] = {"enabled": False}  # one frame; a [reconstruction] section says so again

    # --- compression, reconstruction ---------------------------------------------------------
    def _compression(self, comp: dict) -> None:
        where = "compression"
        for key in comp:
            if key not in ("res_dir", "img_dir", "img_ext", "algo", "settings"):
                self.touch(where, key, subtree=True)
                self.problem(f"{where}.{key}: unknown key")
        algo = self.text(comp, "algo", where, "png")
        if algo is None:
            return
        if algo.lower() not in _CODECS:
            self.problem(f"{where}.algo = {_short(algo)}: no equivalent (known: {', '.join(sorted(_CODECS))})")
            return
        out = {"codec": _CODECS[algo.lower()]}
        settings = self.obj(comp, "settings", where, required=False) or {}
        for key in settings:
            if key == "level":
                level = self.num(settings, "level", f"{where}.settings", nonnegative=True)
                if level is not None:
                    out["level"] = level
            else:
                self.touch(f"{where}.settings", key, subtree=True)
                self.warn(f"{where}.settings.{key}: ignored (only 'level' has an equivalent)")
        for key in ("res_dir", "img_dir", "img_ext"):
            if key in comp:
                self.text(comp, key, where)
        if any(k in comp for k in ("res_dir", "img_dir", "img_ext")):
            self.warn(f"{where}: res_dir/img_dir/img_ext ignored (the compress stage reads the composed frames)")
        if algo.lower() in ("bz2", "gzip", "lzma"):
            self.warn(f"{where}.algo = {algo}: here it compresses the raw frame array")
        if not self.stages_run["compression"]:
            self.warn(f"{where}: SISPO did not compress with these options; here every run compresses")
        self.raw["compression"] = out

    def _reconstruction(self, rec: dict) -> None:
        where = "reconstruction"
        known = {"res_dir", "export_type", "focal", "cam_model", "geo_model", "num_overlaps", "use_prior",
                 "use_upright", "force_compute", "descriptor", "d_preset", "method", "refine_options",
                 "reduce_memory"}
        for key in rec:
            if key not in known:
                self.touch(where, key, subtree=True)
                self.problem(f"{where}.{key}: unknown key")
        out: dict = {"enabled": True}
        overlap = self.num(rec, "num_overlaps", where, required=False, positive=True, integer=True)
        if overlap is not None:
            out["overlap"] = overlap
        prior = self.flag(rec, "use_prior", where)
        out["mappers"] = ["incremental", "prior"] if prior else ["incremental"]
        descriptor = self.text(rec, "descriptor", where, "SIFT")
        if descriptor is not None and descriptor.upper() != "SIFT":
            self.problem(f"{where}.descriptor = {_short(descriptor)}: only SIFT is available (pycolmap)")
        ignored = [k for k in sorted(known - {"num_overlaps", "use_prior", "descriptor"}) if k in rec]
        for k in ignored:
            self.touch(where, k, subtree=True)
        if ignored:
            self.warn(f"{where}: OpenMVG/OpenMVS options ignored ({', '.join(ignored)}); intrinsics come from "
                      "the instrument")
        if not self.stages_run["reconstruction"] and not self.intended:
            out["enabled"] = False
            self.warn(f"{where}: SISPO did not reconstruct with these options (no --with-reconstruction): "
                      "reconstruction.enabled = false")
        oneshot = isinstance(self.raw.get("scene"), dict) and self.raw["scene"].get("kind") == "states"
        if oneshot and out["enabled"]:
            out["enabled"] = False
            self.warn(f"{where}: one frame cannot be reconstructed: reconstruction.enabled = false")
        self.raw["reconstruction"] = out


def convert_definition(data, warn, version: str | None = None, as_intended: bool = False,
                       base: Path | None = None) -> dict:
    """Convert a parsed SISPO definition into a raw project mapping.

    Parameters
    ----------
    data : dict
        The parsed ``definition.json``.
    warn : callable
        Called with each warning (one line each).
    version : {'0.1.0', '0.2.0'}, optional
        Force the SISPO version; default: detected from the keys (:func:`detect_version`).
    as_intended : bool
        Read the file's evident intent instead of what SISPO's code did with it.
    base : Path, optional
        Folder of the definition (where a mesh it names is looked for).

    Raises
    ------
    LegacyError
        Listing every problem of the file.
    """
    if not isinstance(data, dict):
        raise LegacyError(f"top level = {_short(data)}: expected a JSON object {{...}}")
    if version is None:
        version, why = detect_version(data)
        if version is None:
            raise LegacyError(f"cannot tell the SISPO version: {why}")
        warn(f"SISPO {version} definition ({why})")
    elif version not in VERSIONS:
        raise LegacyError(f"--from-version {version!r}: expected one of {', '.join(VERSIONS)}")
    else:
        warn(f"SISPO {version} definition (--from-version)")
    conv = _Converter(data, version, as_intended, base)
    raw = conv.convert()
    for path in conv.unread(data):  # a key no conversion read would be dropped silently: refuse it
        if not any(path in p for p in conv.problems):
            conv.problem(f"{ascii(path)[1:-1]}: no equivalent in SISPO Studio (not read by the SISPO {version} import)")
    if conv.problems:
        raise LegacyError(conv.problems)
    if isinstance(raw.get("orbit"), dict):
        raw["orbit"].pop("_si", None)
    for w in conv.warnings:
        warn(w)
    return raw


def import_definition(path: str | Path, out_path: str | Path | None = None, version: str | None = None,
                      as_intended: bool = False) -> tuple[Project, list[str]]:
    """Read a ``definition.json`` and return the validated project and the warnings.

    ``out_path`` sets where the project will live (paths resolve from there).
    """
    path = Path(path)
    try:
        text = path.read_bytes().decode("utf-8")
        data = json.loads(text)
    except FileNotFoundError:
        raise LegacyError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise LegacyError(f"{path}: is a folder, not a definition.json") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LegacyError(f"{path}: not a JSON file ({str(exc).splitlines()[0]})") from None
    except RecursionError:
        raise LegacyError(f"{path}: nesting too deep") from None
    warnings: list[str] = []
    raw = convert_definition(data, warnings.append, version, as_intended, base=path.parent)
    try:
        project = project_from_raw(raw, Path(out_path) if out_path else path)
    except ProjectError as exc:
        raise LegacyError(f"the converted project is invalid: {exc}") from None
    return project, warnings
