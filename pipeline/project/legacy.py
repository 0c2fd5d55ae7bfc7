"""Import of the predecessor's ``definition.json`` (SISPO 0.1.0) into a project.

Known pitfalls of that format are converted explicitly, each with a warning:
angles in degrees, ``a`` in au, ecliptic elements that SISPO used as
equatorial, ``att.rotation_rate`` that is really a period in seconds, Cycles
``samples`` that were squared, ``aperture_d`` in centimetres, dates without
a time scale (read as UTC, as Orekit's ``getUTC()`` did). Options with no
equivalent (plugins, unknown keys) are errors.
"""

from __future__ import annotations

import json
import re
from pathlib import Path

from .io import Project, project_from_raw
from .schema import SCHEMA_VERSION


class LegacyError(ValueError):
    """The definition cannot be converted; the message names the key."""


_SIM_KEYS = {
    "res_dir", "duration", "encounter_date", "frames", "encounter_distance", "encounter_dist",
    "relative_velocity", "with_terminator", "with_sunnyside", "timesampler_mode", "slowmotion_factor",
    "exposure", "samples", "device", "tile", "tile_size", "starcat", "starcat_dir", "sun", "lightref", "sssb",
    "instrument", "with_infobox", "with_clipping",
}
_TOP_KEYS = {"name", "res_dir", "options", "plugins", "orekit_path", "simulation", "compression", "reconstruction"}
_CODECS = {"png": "png", "jpeg": "jpeg", "jpg": "jpeg", "jpeg2000": "jpeg2000", "jp2": "jpeg2000",
           "tiff": "tiff_deflate", "tif": "tiff_deflate", "exr": "exr", "bz2": "bz2", "gzip": "gzip",
           "lzma": "lzma", "zlib": "zlib"}


def _date(value: dict, key: str) -> str:
    try:
        sec = float(value.get("seconds", 0.0))
        whole = int(sec)
        frac = f"{sec - whole:.6f}"[1:] if sec != whole else ""
        return (f"{int(value['year']):04d}-{int(value['month']):02d}-{int(value['day']):02d}T"
                f"{int(value.get('hour', 0)):02d}:{int(value.get('minutes', 0)):02d}:{whole:02d}{frac} UTC")
    except (KeyError, TypeError, ValueError, AttributeError):
        raise LegacyError(f"{key}: expected {{year, month, day, hour, minutes, seconds}}") from None


def _num(section: dict, key: str, where: str, default=None):
    value = section.get(key, default)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise LegacyError(f"{where}.{key} = {value!r}: expected a number")
    return float(value)


def _check_keys(section: dict, known: set[str], where: str) -> None:
    for key in section:
        if key not in known:
            raise LegacyError(f"{where}.{key}: no equivalent in SISPO Studio (unknown SISPO 0.1.0 key)")


def _orbit(sssb: dict, warn) -> dict:
    trj = sssb.get("trj")
    if not isinstance(trj, dict):
        raise LegacyError("simulation.sssb.trj: required (the body's orbital elements)")
    where = "simulation.sssb.trj"
    orbit = {
        "frame": "ecliptic_j2000",
        "epoch": _date(trj.get("date"), f"{where}.date"),
        "a": f"{_num(trj, 'a', where)!r} au",
        "e": _num(trj, "e", where),
    }
    for key in ("i", "omega", "Omega", "M"):
        orbit[key] = f"{_num(trj, key, where)!r} deg"
    warn(f"{where}: a read in au and i, omega, Omega, M in degrees")
    warn(f"{where}: SISPO 0.1.0 used these (JPL ecliptic) elements as equatorial EME2000; imported as ecliptic_j2000")
    warn(f"{where}.date: no time scale in SISPO 0.1.0; read as UTC (Orekit's getUTC)")
    if "P" in trj:
        warn(f"{where}.P: period ignored; it follows from a and mu")
    return orbit


def _body(sssb: dict, name: str, warn) -> dict:
    body = {"name": name, "shape": "procedural", "diameter": "780 m"}
    model = sssb.get("model", {}).get("file", "") if isinstance(sssb.get("model"), dict) else ""
    suffix = Path(str(model).replace("\\", "/")).suffix.lower()
    if suffix in (".obj", ".ply", ".stl", ".glb", ".gltf"):
        body.update(shape="file", shape_file=Path(str(model).replace("\\", "/")).name, shape_unit="km")
        warn(f"simulation.sssb.model: mesh '{body['shape_file']}' must sit beside the project; check its unit")
    elif model:
        warn(f"simulation.sssb.model: Blender file '{model}' is not read; a procedural shape is used "
             "(export the mesh to OBJ and set body.shape = 'file')")
    warn("body.diameter: not given in definition.json; set to 780 m (Didymos), change it for your body")
    att = sssb.get("att", {})
    if "rotation_rate" in att:
        period = _num(att, "rotation_rate", "simulation.sssb.att")
        if period > 0:
            body["rotation_period"] = f"{period!r} s"
            warn(f"simulation.sssb.att.rotation_rate = {period:g}: it is a period in seconds, "
                 f"imported as body.rotation_period = {period:g} s")
    for old, new in (("RA", "pole_ra"), ("Dec", "pole_dec")):
        if old in att:
            body[new] = f"{_num(att, old, 'simulation.sssb.att')!r} deg"
    if "albedo" in sssb:
        body["albedo"] = _num(sssb, "albedo", "simulation.sssb")
    if "max_dim" in sssb:
        warn("simulation.sssb.max_dim: ignored (mesh resolution is chosen from the scenario)")
    return body


def _instrument(inst: dict, warn) -> tuple[dict, dict]:
    where = "simulation.instrument"
    res = inst.get("res")
    if not (isinstance(res, list) and len(res) == 2):
        raise LegacyError(f"{where}.res: expected [width, height]")
    out = {"width": int(res[0]), "height": int(res[1]),
           "pixel_pitch": f"{_num(inst, 'pix_l', where)!r} um",
           "focal_length": f"{_num(inst, 'focal_l', where)!r} mm",
           "aperture": f"{_num(inst, 'aperture_d', where)!r} cm"}
    warn(f"{where}.aperture_d = {inst['aperture_d']:g}: read in cm ({10 * inst['aperture_d']:g} mm)")
    if "wavelength" in inst:
        out["wavelength"] = f"{_num(inst, 'wavelength', where)!r} nm"
    if "quantum_eff" in inst:
        out["quantum_efficiency"] = _num(inst, "quantum_eff", where)
    if "color_depth" in inst:
        out["bit_depth"] = int(_num(inst, "color_depth", where))
    sensor = {}
    if "chip_noise" in inst:
        sensor["read_noise"] = f"{_num(inst, 'chip_noise', where)!r} e-"
        warn(f"{where}.chip_noise: imported as sensor.read_noise in electrons")
    _check_keys(inst, {"res", "pix_l", "focal_l", "aperture_d", "wavelength", "quantum_eff", "color_depth",
                       "chip_noise"}, where)
    return out, sensor


def _compression(comp: dict, warn) -> dict:
    algo = str(comp.get("algo", "png")).lower()
    if algo not in _CODECS:
        raise LegacyError(f"compression.algo = {algo!r}: no equivalent (known: {', '.join(sorted(_CODECS))})")
    out = {"codec": _CODECS[algo]}
    level = comp.get("settings", {}).get("level") if isinstance(comp.get("settings"), dict) else None
    if level is not None:
        out["level"] = level
    if algo in ("bz2", "gzip", "lzma"):
        warn(f"compression.algo = {algo}: crashed in SISPO 0.1.0; here it compresses the raw frame array")
    return out


def _reconstruction(rec: dict, warn) -> dict:
    out: dict = {"enabled": True}
    if "num_overlaps" in rec:
        out["overlap"] = int(rec["num_overlaps"])
    out["mappers"] = ["incremental", "prior"] if rec.get("use_prior") else ["incremental"]
    descriptor = str(rec.get("descriptor", "SIFT")).upper()
    if descriptor != "SIFT":
        raise LegacyError(f"reconstruction.descriptor = {descriptor!r}: only SIFT is available (pycolmap)")
    ignored = [k for k in ("focal", "cam_model", "geo_model", "d_preset", "method", "refine_options",
                           "reduce_memory", "export_type", "use_upright", "force_compute", "res_dir") if k in rec]
    if ignored:
        warn("reconstruction: OpenMVG/OpenMVS options ignored (" + ", ".join(ignored) +
             "); intrinsics come from the instrument")
    return out


def convert_definition(data: dict, warn) -> dict:
    """Convert a parsed SISPO 0.1.0 definition into a raw project mapping."""
    if not isinstance(data, dict):
        raise LegacyError("top level: expected a JSON object")
    _check_keys(data, _TOP_KEYS | _SIM_KEYS, "definition")
    if data.get("plugins"):
        raise LegacyError(f"plugins = {data['plugins']!r}: plugins have no equivalent in SISPO Studio")
    sim = data.get("simulation", data)
    _check_keys(sim, _SIM_KEYS, "simulation")
    name = str(data.get("name", "imported"))
    encounter = {"date": _date(sim.get("encounter_date"), "simulation.encounter_date"),
                 "distance": f"{_num(sim, 'encounter_distance' if 'encounter_distance' in sim else 'encounter_dist', 'simulation')!r} m"}
    warn("simulation.encounter_date: no time scale in SISPO 0.1.0; read as UTC")
    if "relative_velocity" in sim:
        encounter["speed"] = f"{_num(sim, 'relative_velocity', 'simulation')!r} m/s"
    else:
        encounter["speed"] = "10 km/s"
        warn("simulation.relative_velocity: missing; SISPO 0.1.0 default 10 km/s used")
    encounter["side"] = "with_terminator" if sim.get("with_terminator") else "with_sunnyside"
    sampling = {"duration": f"{_num(sim, 'duration', 'simulation')!r} s", "frames": int(_num(sim, "frames", "simulation"))}
    mode = int(sim.get("timesampler_mode", 1))
    sampling["mode"] = {1: "linear", 2: "sinh"}.get(mode)
    if sampling["mode"] is None:
        raise LegacyError(f"simulation.timesampler_mode = {mode}: expected 1 (linear) or 2 (sinh)")
    if "slowmotion_factor" in sim:
        sampling["slowmotion_factor"] = _num(sim, "slowmotion_factor", "simulation")
    sensor: dict = {}
    exposure = float(sim.get("exposure", 0) or 0)
    if exposure > 0:
        sampling["exposure"] = f"{exposure!r} s"
    else:
        sensor["exposure_mode"] = "auto"
        warn("simulation.exposure = 0: SISPO normalised each frame to its maximum; imported as sensor.exposure_mode = 'auto'")
    render: dict = {}
    if "samples" in sim:
        n = int(_num(sim, "samples", "simulation"))
        render["samples"] = max(1, n * n)
        warn(f"simulation.samples = {n}: Cycles squared it in SISPO 0.1.0, imported as render.samples = {n * n} "
             "(consider 'auto', chosen from shot noise)")
    if str(sim.get("device", "AUTO")).upper() in ("CPU", "GPU"):
        render["device"] = str(sim["device"]).upper()
    for key, text in (("tile", "tile size is Cycles' own choice"), ("tile_size", "tile size is Cycles' own choice"),
                      ("sun", "no Sun mesh is needed (sun lamp of the true angular size)"),
                      ("lightref", "the calibration disk is replaced by the radiometric model"),
                      ("starcat", "UCAC4 is replaced by the bundled Gaia DR3 catalogue"),
                      ("starcat_dir", "UCAC4 is replaced by the bundled Gaia DR3 catalogue"),
                      ("with_clipping", "clipping follows from the sensor's full well"),
                      ("res_dir", "results go to output.dir inside the project folder")):
        if key in sim:
            warn(f"simulation.{key}: ignored; {text}")
    sssb = sim.get("sssb")
    if not isinstance(sssb, dict):
        raise LegacyError("simulation.sssb: required")
    instrument, sensor_noise = _instrument(sim.get("instrument", {}), warn)
    sensor.update(sensor_noise)
    slug = re.sub(r"[^A-Za-z0-9_-]+", "_", name).strip("_") or "imported"
    raw = {"schema_version": SCHEMA_VERSION,
           "project": {"name": name, "description": "Imported from SISPO 0.1.0 definition.json"},
           "body": _body(sssb, name, warn), "orbit": _orbit(sssb, warn), "encounter": encounter,
           "sampling": sampling, "instrument": instrument, "output": {"dir": f"results/{slug}"}}
    if render:
        raw["render"] = render
    if sensor:
        raw["sensor"] = sensor
    raw["stars"] = {"enabled": True}
    if "with_infobox" in sim:
        warn("simulation.with_infobox: the info box goes on preview images only, never on science frames")
    if isinstance(data.get("compression"), dict):
        raw["compression"] = _compression(data["compression"], warn)
    if isinstance(data.get("reconstruction"), dict):
        raw["reconstruction"] = _reconstruction(data["reconstruction"], warn)
    return raw


def import_definition(path: str | Path, out_path: str | Path | None = None) -> tuple[Project, list[str]]:
    """Read a ``definition.json`` and return the validated project and the warnings.

    ``out_path`` sets where the project will live (paths resolve from there).
    """
    try:
        data = json.loads(Path(path).read_text("utf-8"))
    except FileNotFoundError:
        raise LegacyError(f"{path}: no such file") from None
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise LegacyError(f"{path}: not a JSON file ({exc})") from None
    warnings: list[str] = []
    raw = convert_definition(data, warnings.append)
    project = project_from_raw(raw, Path(out_path) if out_path else Path(path))
    return project, warnings
