"""The project schema: one pydantic model per section of a ``*.sispo`` file.

Every dimensional field is written with a unit in the file and held in SI
(float64) after validation; dates are :class:`~pipeline.timescales.Epoch` in
TDB. ``SCHEMA_VERSION`` is the version this code writes; older files are
upgraded by :mod:`pipeline.project.migrations`.
"""

from __future__ import annotations

import math
from typing import Any, Literal, Optional, Union

from pydantic import BaseModel, ConfigDict, Field, model_validator

from ..compress.codecs import CODECS
from ..reconstruct.dense_methods import DENSE_METHODS
from ..reconstruct.mappers import MAPPERS
from ..reconstruct.meshers import MESHERS
from ..reconstruct.refine import REFINERS
from ..render.engines import ENGINES
from .fields import (
    Angle,
    Duration,
    Electrons,
    EpochField,
    Inclination,
    Latitude,
    Length,
    Speed,
    backend_name,
    cosmetic,
    integer,
    number,
    quantity,
)

SCHEMA_VERSION = 2  # 2: [[bodies]] (a binary or multiple system); [body] stays the one-body case

SHAPE_RESOURCES = ("steins", "toutatis", "gaspra")
# backend names come from their registries (a new backend is one file in its package)
Codec = backend_name(CODECS)


class Section(BaseModel):
    """Base of all sections: unknown keys rejected, values immutable after validation."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=True)


class ProjectInfo(Section):
    """Descriptive information; nothing here affects results."""

    name: str = cosmetic("untitled", "Project name shown in the GUI and report.")
    description: str = cosmetic("", "Free text.")
    color: str = cosmetic("#1f77b4", "Colour used for this project in plots.")


class Body(Section):
    """The small body: truth shape, size, surface and rotation."""

    name: str = cosmetic("body", "Label of the body.")
    shape: str = Field("procedural", description="'procedural', 'file', or a shipped model name.")
    shape_file: Optional[str] = Field(
        None, description="Mesh file (OBJ/PLY/STL/glTF, or a Blender .blend with shape_object) when shape = 'file'.")
    shape_object: Optional[str] = Field(
        None, description="Name of the mesh object to read when shape_file is a .blend file (its world transform "
                          "and modifiers applied); only for .blend files.")
    shape_unit: Literal["m", "km"] = Field("km", description="Length unit of the vertices in shape_file.")
    diameter: quantity("length", gt=0.0, sane=(0.1, 1e7, "a small body from a 10 cm boulder to a 10 000 km world")) = Field(
        ..., description="Volume-equivalent diameter [m].")
    axis_ratios: tuple[number(gt=0, le=1), number(gt=0, le=1)] = Field(
        (0.9, 0.75), description="b/a and c/a of the procedural shape."
    )
    seed: integer(ge=0) = Field(0, description="Seed of the procedural shape and albedo texture.")
    relief: number(ge=0, le=0.5) = Field(0.06, description="Procedural relief amplitude as a fraction of the radius.")
    craters: integer(ge=0, le=100_000) = Field(150, description="Number of procedural craters (N(>D) ~ D^-2).")
    boulders: integer(ge=0, le=100_000) = Field(300, description="Number of procedural boulders (N(>D) ~ D^-3).")
    max_faces: integer(ge=80, le=50_000_000) = Field(
        1_310_720, description="Memory cap on procedural faces; facets otherwise <= 0.5 px at closest approach.")
    albedo: number(gt=0, le=1) = Field(0.15, description="Albedo (see albedo_convention).")
    albedo_convention: Literal["geometric", "lambert"] = Field(
        "geometric", description="'geometric': albedo is the geometric albedo p; 'lambert': the law's own parameter.")
    reflectance: Literal["lambert", "lommel_seeliger", "oren_nayar"] = Field(
        "lommel_seeliger", description="Reflectance law (Lommel-Seeliger is standard for dark asteroids).")
    roughness: number(ge=0, le=1) = Field(0.5, description="Oren-Nayar roughness (used with reflectance = 'oren_nayar').")
    albedo_variation: number(ge=0, le=0.9) = Field(0.1, description="Relative amplitude of the seeded albedo texture.")
    pole_ra: Angle = Field("0 deg", description="Right ascension of the spin pole, ICRF [rad].")
    pole_dec: Latitude = Field("90 deg", description="Declination of the spin pole, ICRF [rad].")
    prime_meridian: Angle = Field("0 deg", description="Prime-meridian angle W0 at rotation_epoch [rad].")
    rotation_period: quantity("time", nonzero=True) = Field(
        "2.26 h", description="Sidereal rotation period [s]; negative: retrograde (W decreases, as IAU W-rates may).")
    rotation_epoch: Optional[EpochField] = Field(
        None, description="Epoch of W0; default: encounter date (scene.epoch for explicit-state scenes).")

    @model_validator(mode="after")
    def _shape_source(self) -> "Body":
        if self.shape not in ("procedural", "file") + SHAPE_RESOURCES:
            raise ValueError(
                f"body.shape = {self.shape!r}: expected 'procedural', 'file' or one of "
                + ", ".join(SHAPE_RESOURCES)
            )
        if self.shape == "file" and not self.shape_file:
            raise ValueError("body.shape_file: required when body.shape = 'file'")
        blend = self.shape == "file" and str(self.shape_file).lower().endswith(".blend")
        if self.shape_object is not None and not blend:
            raise ValueError(f"body.shape_object = {self.shape_object!r}: only for a .blend body.shape_file "
                             "(with body.shape = 'file')")
        if self.shape_object is not None and not self.shape_object.strip():
            raise ValueError("body.shape_object = '': expected the name of a mesh object in the .blend file")
        return self


class SatelliteOrbit(Section):
    """Keplerian orbit of a secondary about the primary's centre (two-body, the primary's reflex neglected).

    ``frame = 'primary_equator'``: the elements refer to the primary's equator (inertial: its pole
    ``pole_ra``/``pole_dec``), x axis towards the ascending node of that equator on the ICRF equator
    (the IAU convention for satellite orbits); ``'icrf'``: to the ICRF equator and equinox.
    """

    frame: Literal["primary_equator", "icrf"] = Field(
        "primary_equator", title="Reference frame",
        description="'primary_equator': the primary's equator and its node on the ICRF equator; 'icrf'.")
    a: quantity("length", gt=0.0, sane=(1.0, 1e10, "a satellite orbit from 1 m to 10 million km")) = Field(
        ..., title="Semi-major axis", description="Semi-major axis about the primary's centre [m].")
    e: number(ge=0, lt=1) = Field(0.0, title="Eccentricity", description="Eccentricity (bound orbits only).")
    i: Inclination = Field("0 deg", title="Inclination", description="Inclination to the frame's equator [rad].")
    Omega: Angle = Field("0 deg", title="Ascending node", description="Longitude of the ascending node [rad].")
    omega: Angle = Field("0 deg", title="Argument of periapsis", description="Argument of periapsis [rad].")
    M: Angle = Field("0 deg", title="Mean anomaly at epoch", description="Mean anomaly at the epoch [rad].")
    epoch: Optional[EpochField] = Field(
        None, title="Epoch", description="Epoch of the elements; default: the scene's t = 0 (encounter date or "
                                         "scene.epoch).")
    period: Optional[Duration] = Field(
        None, title="Orbital period", description="Orbital period [s]; default: from gm (Kepler's third law).")
    gm: Optional[quantity("gm", gt=0)] = Field(
        None, title="GM of the system", description="G (M1 + M2) [m^3/s^2] when no period is given.")

    @model_validator(mode="after")
    def _period_or_gm(self) -> "SatelliteOrbit":
        if self.period is None and self.gm is None:
            raise ValueError("bodies.orbit: give period or gm (the period follows from Kepler's third law)")
        if self.period is not None and self.gm is not None:
            raise ValueError("bodies.orbit: give period or gm, not both (one follows from the other)")
        return self


class BodyEntry(Body):
    """One body of a multiple system (``[[bodies]]``): the [body] fields plus role, orbit and rotation.

    The primary (``role = 'primary'``, or the ``[body]`` table) is the body the fly-by, the camera and the
    reconstruction refer to; each secondary has an orbit about it (``[bodies.orbit]``,
    :class:`SatelliteOrbit`) and a synchronous or its own rotation.
    """

    # a secondary's name labels its products (scene facts, report rows), so it is in the keys: not cosmetic
    name: str = Field("body", title="Name", description="Label of the body (a secondary's is in its products).")

    role: Literal["primary", "secondary"] = Field(
        "secondary", title="Role", description="'primary': the body the fly-by and the camera refer to (one); "
                                               "'secondary': orbits the primary.")
    orbit: Optional[SatelliteOrbit] = Field(
        None, title="Orbit about the primary", description="Keplerian orbit of a secondary about the primary.")
    synchronous: bool = Field(
        True, title="Synchronous rotation", description="Secondary: body +x axis towards the primary, +z along "
        "the orbit normal (tidally locked); false: its own pole, W0 and rotation_period.")

    @model_validator(mode="after")
    def _role_orbit(self) -> "BodyEntry":
        if self.role == "secondary" and self.orbit is None:
            raise ValueError(f"bodies ({self.name!r}): a secondary needs an [bodies.orbit] table")
        if self.role == "primary" and self.orbit is not None:
            raise ValueError(f"bodies ({self.name!r}): the primary has no orbit table (its orbit is [orbit])")
        return self

    def as_body(self) -> Body:
        """The plain :class:`Body` of this entry (role, orbit and synchronous dropped)."""
        data = {k: getattr(self, k) for k in Body.model_fields}
        return Body.model_validate(data)


BODY_ENTRY_ONLY = tuple(n for n in BodyEntry.model_fields if n not in Body.model_fields)


class Orbit(Section):
    """Heliocentric osculating Keplerian elements of the body."""

    frame: Literal["ecliptic_j2000", "icrf"] = "ecliptic_j2000"
    epoch: EpochField = Field(..., description="Epoch of the elements (with time scale).")
    a: quantity("length", nonzero=True, sane=(1e7, 1e16, "a heliocentric orbit between 10 000 km and about "
                                                        "67 000 au")) = Field(
        ..., title="Semi-major axis a", description="Semi-major axis [m]; negative for e > 1.")
    e: number(ge=0, le=1e3) = Field(..., title="Eccentricity e", description="Eccentricity.")
    i: Inclination = Field(..., title="Inclination i", description="Inclination [rad].")
    omega: Angle = Field(..., title="Argument of periapsis ω", description="Argument of periapsis [rad].")
    Omega: Angle = Field(..., title="Ascending node Ω", description="Longitude of the ascending node [rad].")
    M: Angle = Field(..., title="Mean anomaly M", description="Mean anomaly at epoch [rad].")
    mu: quantity("gm", gt=0) = Field("1.32712440018e20 m3/s2", title="GM μ", description="GM of the central body [m^3/s^2].")

    @model_validator(mode="after")
    def _a_consistent_with_e(self) -> "Orbit":
        if self.e < 1 and self.a <= 0:
            raise ValueError(f"orbit.a = {self.a:g} m: expected a > 0 for an ellipse (e < 1)")
        if self.e > 1 and self.a >= 0:
            raise ValueError(f"orbit.a = {self.a:g} m: expected a < 0 for a hyperbola (e > 1), a = -q/(e-1)")
        if self.e == 1:
            raise ValueError("orbit.e = 1: a parabola has no semi-major axis; use e = 1 +/- 1e-9")
        perihelion = abs(self.a * (1.0 - self.e))
        if perihelion < 1e7:
            raise ValueError(f"orbit.a = {self.a:g} m with e = {self.e:g}: perihelion {perihelion:g} m is inside "
                             "10 000 km of the central body's centre (not an orbit the ephemeris can follow)")
        return self


class Encounter(Section):
    """The spacecraft's fly-by relative to the body."""

    date: EpochField = Field(..., description="Closest-approach date (with time scale).")
    distance: quantity("length", gt=0.0, sane=(1e-3, 1e12, "a closest approach within 1e9 km (6.7 au) of the body")) = Field(
        ..., description="Closest-approach distance from the body centre [m].")
    speed: quantity("speed", gt=0.0, sane=(1e-3, 1e6, "a relative speed from 1 mm/s to 1000 km/s (fly-bys are "
                                                        "below 100 km/s)")) = Field(
        ..., description="Relative speed [m/s].")
    approach: Literal["body_velocity", "vector", "radec"] = "body_velocity"
    approach_vector: Optional[tuple[float, float, float]] = None
    approach_ra: Optional[Angle] = None
    approach_dec: Optional[Latitude] = None
    side: Literal["with_sunnyside", "with_terminator", "b_plane_angle"] = "with_sunnyside"
    b_plane_angle: Angle = "0 deg"

    @model_validator(mode="after")
    def _approach_given(self) -> "Encounter":
        if self.approach == "vector":
            v = self.approach_vector
            if v is None or not all(math.isfinite(x) for x in v) or math.hypot(*v) == 0:
                raise ValueError("encounter.approach_vector: expected a non-zero [x, y, z] when approach = 'vector'")
        if self.approach == "radec" and (self.approach_ra is None or self.approach_dec is None):
            raise ValueError("encounter.approach_ra/approach_dec: required when approach = 'radec'")
        return self


class Sampling(Section):
    """Frame times around closest approach."""

    duration: quantity("time", gt=0.0, sane=(1e-6, 3.2e8, "a frame sequence from 1 us to about 10 years")) = Field(
        ..., description="Total time span, centred on closest approach [s].")
    frames: integer(ge=1, le=100_000) = Field(..., description="Number of frames.")
    mode: Literal["linear", "sinh", "list"] = "linear"
    slowmotion_factor: number(gt=0, le=1e6) = Field(10.0, description="Time compression near CA for mode 'sinh'.")
    times: Optional[list[quantity("time")]] = Field(None, description="Explicit times from CA for mode 'list' [s].")
    exposure: quantity("time", gt=0.0, sane=(1e-9, 1e5, "an exposure from 1 ns to about a day")) = Field(
        "1 ms", description="Exposure time per frame [s].")

    @model_validator(mode="after")
    def _times_for_list(self) -> "Sampling":
        if self.mode == "list" and (not self.times or len(self.times) != self.frames):
            raise ValueError("sampling.times: expected a list of 'frames' times when mode = 'list'")
        return self


Position = quantity("length")
Velocity = quantity("speed")
Vec3Number = tuple[number(), number(), number()]


class StateFrame(Section):
    """One frame given by states (``scene.kind = 'states'``): heliocentric ICRF, each value with its unit.

    The camera attitude is one of ``camera_matrix``, ``camera_quaternion`` or ``camera_angle_axis`` (their
    meaning is set by ``scene.attitude`` and ``scene.camera_axes``); none: the boresight is on the body centre
    and +x along the relative velocity, as in a fly-by. The body's attitude is its rotation model (``[body]``
    pole, W0 at rotation_epoch, period) unless the frame gives ``body_pole_ra``/``_dec``/``_prime_meridian``.
    """

    epoch: EpochField = Field(..., description="Epoch of the frame (mid-exposure, with time scale).")
    sc_position: tuple[Position, Position, Position] = Field(..., description="Spacecraft position [m].")
    body_position: tuple[Position, Position, Position] = Field(..., description="Body centre position [m].")
    sc_velocity: tuple[Velocity, Velocity, Velocity] = Field(
        ("0 m/s", "0 m/s", "0 m/s"), description="Spacecraft velocity [m/s] (trajectory export, roll hint).")
    body_velocity: tuple[Velocity, Velocity, Velocity] = Field(
        ("0 m/s", "0 m/s", "0 m/s"), description="Body velocity [m/s].")
    camera_matrix: Optional[tuple[Vec3Number, Vec3Number, Vec3Number]] = Field(
        None, description="3x3 rotation matrix, rows (see scene.attitude).")
    camera_quaternion: Optional[tuple[number(), number(), number(), number()]] = Field(
        None, description="Unit quaternion [w, x, y, z], scalar first, of the same rotation as camera_matrix.")
    camera_angle_axis: Optional[tuple[Angle, number(), number(), number()]] = Field(
        None, description="[angle, x, y, z]: the rotation by angle about the axis (right-handed).")
    body_pole_ra: Optional[Angle] = Field(None, description="Body pole right ascension at this epoch [rad].")
    body_pole_dec: Optional[Latitude] = Field(None, description="Body pole declination at this epoch [rad].")
    body_prime_meridian: Optional[Angle] = Field(None, description="Body prime-meridian angle W at this epoch [rad].")

    @model_validator(mode="after")
    def _one_attitude(self) -> "StateFrame":
        given = [n for n in ("camera_matrix", "camera_quaternion", "camera_angle_axis") if getattr(self, n) is not None]
        if len(given) > 1:
            raise ValueError(f"scene.states: give one camera attitude, not {' and '.join(given)}")
        body = [getattr(self, n) is None for n in ("body_pole_ra", "body_pole_dec", "body_prime_meridian")]
        if any(body) and not all(body):
            raise ValueError("scene.states: body_pole_ra, body_pole_dec and body_prime_meridian go together")
        from ..scene.attitude import AttitudeError, check_rotation, matrix_from_angle_axis, unit_quaternion

        try:  # a matrix that is no rotation, a far-off quaternion norm, a zero axis: refused here, not in a run
            if self.camera_matrix is not None:
                check_rotation(self.camera_matrix, "camera_matrix")
            if self.camera_quaternion is not None:
                unit_quaternion(self.camera_quaternion, "camera_quaternion")
            if self.camera_angle_axis is not None:
                matrix_from_angle_axis(self.camera_angle_axis[0], self.camera_angle_axis[1:])
        except AttitudeError as exc:
            raise ValueError(str(exc)) from None
        return self


class Scene(Section):
    """How the geometry is given: a B-plane fly-by from [orbit] + [encounter], or explicit states."""

    kind: Literal["flyby", "states", "oem", "spice"] = Field(
        "flyby", description="'flyby': [orbit] + [encounter] + [sampling]; 'states': the frames of scene.states; "
        "'oem': [sampling] times around scene.epoch, states from CCSDS OEM files, attitudes from AEM files; "
        "'spice': the same from SPICE kernels (SPK, CK + frames kernel, meta-kernels).")
    epoch: Optional[EpochField] = Field(
        None, description="Reference epoch (t = 0): default the first state's epoch ('states'); required for "
        "'oem' and 'spice'.")
    sc_oem: Optional[str] = Field(None, description="CCSDS OEM of the spacecraft (heliocentric, ICRF), in the "
                                                    "project folder ('oem').")
    body_oem: Optional[str] = Field(None, description="CCSDS OEM of the body centre ('oem').")
    camera_aem: Optional[str] = Field(None, description="CCSDS AEM: ICRF -> camera frame (scene.camera_axes); "
                                                        "none: boresight on the body centre ('oem').")
    body_aem: Optional[str] = Field(None, description="CCSDS AEM: ICRF -> body-fixed; none: the [body] rotation model.")
    spice_kernels: list[str] = Field(default_factory=list, description="SPICE kernels or meta-kernels in the project "
                                     "folder ('spice'); a meta-kernel's paths are relative to it.")
    spice_sc: Optional[str] = Field(None, description="NAIF name or ID of the spacecraft ('spice').")
    spice_body: Optional[str] = Field(None, description="NAIF name or ID of the body ('spice').")
    spice_camera_frame: Optional[str] = Field(None, description="SPICE frame of the camera (CK + FK; axes per "
                                              "scene.camera_axes); none: boresight on the body centre.")
    spice_body_frame: Optional[str] = Field(None, description="SPICE body-fixed frame; none: the [body] rotation model.")
    attitude: Literal["icrf_to_camera", "camera_to_icrf"] = Field(
        "icrf_to_camera", description="What the camera rotation maps: 'icrf_to_camera': v_cam = R v_icrf (Orekit's "
        "attitude, SPICE's C-matrix); 'camera_to_icrf': v_icrf = R v_cam (the camera axes' directions in ICRF).")
    camera_axes: Literal["opencv", "blender", "sispo"] = Field(
        "opencv", description="Camera axes the attitude refers to: 'opencv' +z boresight, +x right, +y down; "
        "'blender' -z boresight, +y up, +x right (Blender, OpenGL); 'sispo' +x boresight, +z up (SISPO 0.2.0).")
    states: list[StateFrame] = Field(default_factory=list, description="The frames of a 'states' scene, in time order.")

    @model_validator(mode="after")
    def _states_given(self) -> "Scene":
        if self.kind == "states":
            if not self.states:
                raise ValueError("scene.states: at least one [[scene.states]] table is needed when kind = 'states'")
            for k in range(1, len(self.states)):
                if self.states[k].epoch.seconds_since(self.states[k - 1].epoch) < 0:
                    raise ValueError(f"scene.states[{k}].epoch: states must be in time order")
        elif self.states:
            raise ValueError(f"scene.states: given, but scene.kind = {self.kind!r} (set kind = 'states')")
        files = ("sc_oem", "body_oem", "camera_aem", "body_aem")
        if self.kind == "oem":
            for name in ("epoch", "sc_oem", "body_oem"):
                if getattr(self, name) is None:
                    raise ValueError(f"scene.{name}: required when scene.kind = 'oem'")
            for name in files:
                value = getattr(self, name)
                if value is not None and (not value or "\x00" in value):
                    raise ValueError(f"scene.{name}: expected a file name")
                if value is not None and (value.startswith(("/", "\\")) or ".." in value.replace("\\", "/").split("/")
                                          or (len(value) > 1 and value[1] == ":")):
                    raise ValueError(f"scene.{name} = {value!r}: expected a file inside the project folder")
        elif any(getattr(self, n) is not None for n in files):
            raise ValueError(f"scene.sc_oem/body_oem/camera_aem/body_aem: given, but scene.kind = {self.kind!r}")
        spice = ("spice_sc", "spice_body", "spice_camera_frame", "spice_body_frame")
        if self.kind == "spice":
            for name in ("epoch", "spice_sc", "spice_body"):
                if getattr(self, name) is None:
                    raise ValueError(f"scene.{name}: required when scene.kind = 'spice'")
            if not self.spice_kernels:
                raise ValueError("scene.spice_kernels: at least one kernel (or meta-kernel) when scene.kind = 'spice'")
            for value in self.spice_kernels:
                if not value or "\x00" in value or value.startswith(("/", "\\")) or (len(value) > 1 and value[1] == ":") \
                        or ".." in value.replace("\\", "/").split("/"):
                    raise ValueError(f"scene.spice_kernels: {value!r} is not a file inside the project folder")
        elif self.spice_kernels or any(getattr(self, n) is not None for n in spice):
            raise ValueError(f"scene.spice_*: given, but scene.kind = {self.kind!r}")
        return self


class Pointing(Section):
    """Camera pointing errors (boresight nominally on the body centre; roll: +x along the relative velocity)."""

    bias_x: Angle = Field("0 arcsec", description="Constant rotation about camera +x (moves the image in y) [rad].")
    bias_y: Angle = Field("0 arcsec", description="Constant rotation about camera +y (moves the image in x) [rad].")
    random_sigma: quantity("angle", ge=0) = Field("0 arcsec", description="Per-frame random error, sigma per axis [rad].")
    jitter_rate: quantity("angular_rate", ge=0) = Field("0 arcsec/s", description="Jitter rate during the exposure [rad/s].")
    seed: integer(ge=0) = 0
    target: Literal["primary", "barycentre"] = Field(
        "primary", title="Pointing target", description="Nominal boresight on the primary's centre or on the "
        "system's barycentre (a multiple system, fly-by scenes).")


class Instrument(Section):
    """Camera and detector geometry."""

    width: integer(ge=1, le=16384) = Field(..., description="Image width [px].")
    height: integer(ge=1, le=16384) = Field(..., description="Image height [px].")
    pixel_pitch: quantity("length", gt=0.0, sane=(1e-7, 1e-2, "a detector pixel from 0.1 um to 1 cm")) = Field(
        ..., description="Pixel pitch [m].")
    focal_length: quantity("length", gt=0.0, sane=(1e-4, 100.0, "a camera focal length from 0.1 mm to 100 m")) = Field(
        ..., description="Focal length [m].")
    aperture: quantity("length", gt=0.0, sane=(1e-4, 100.0, "an aperture from 0.1 mm to 100 m")) = Field(
        ..., description="Aperture diameter [m].")
    wavelength: quantity("length", gt=0.0, sane=(1e-8, 1e-3, "a wavelength from 10 nm (UV) to 1 mm")) = Field(
        "550 nm", description="Central wavelength [m].")
    quantum_efficiency: number(gt=0, le=1) = 0.25
    bit_depth: integer(ge=1, le=16) = 8


class Render(Section):
    """Final-frame renderer settings."""

    engine: backend_name(ENGINES) = Field("cycles", description="Render engine (pipeline/render/engines/).")
    samples: Union[Literal["auto"], integer(ge=1, le=1_000_000)] = "auto"
    noise_fraction: number(gt=0, le=1) = Field(0.33, description="Render noise / shot noise for samples='auto'.")
    adaptive_threshold: number(ge=0, le=1) = Field(0.0, description="Cycles adaptive sampling noise threshold (0: off).")
    max_bounces: integer(ge=0, le=64) = Field(2, description="Light bounces (airless body: direct light dominates).")
    device: Literal["AUTO", "CPU", "GPU"] = Field("AUTO", json_schema_extra={"affects_output": False})
    denoise: bool = Field(False, description="OpenImageDenoise on the render (alters noise statistics).")
    passes: list[Literal["depth", "normal"]] = Field(default_factory=list, description="Extra EXR passes.")
    noise_check: bool = Field(True, description="Measure render noise at CA (two seeds at N/16, N/4, N spp) for the report.")
    crop_margin: integer(ge=0, le=4096) = Field(
        16, description="Render window: margin around the body's projected box [px] (pixels outside stay black).")
    seed: integer(ge=0) = 0
    chunk_size: Union[Literal["auto"], integer(ge=1, le=10_000)] = Field(
        "auto", description="Frames per render worker; 'auto': the frames split evenly over the jobs, one worker "
                            "(start-up, mesh, BVH) per job for the whole run.",
        json_schema_extra={"affects_output": False})
    frame_timeout: Union[Literal["auto"], quantity("time", gt=0)] = Field(
        "auto", description="A worker silent this long per frame is killed; 'auto': 4x the frame's expected time "
                            "(pixels x samples x measured rate), at least 120 s.",
        json_schema_extra={"affects_output": False})


class Stars(Section):
    """Star background from Gaia DR3."""

    enabled: bool = True
    faint_population: bool = False
    seed: integer(ge=0) = 0


class Sensor(Section):
    """Detector radiometry and noise."""

    read_noise: Electrons = "5 e-"
    dark_current: quantity("electron_rate", ge=0) = "0.5 e-/s"
    full_well: quantity("electrons", gt=0) = "20 ke-"
    gain: Union[Literal["auto"], quantity("gain", gt=0)] = Field("auto", description="'auto': full well maps to full scale.")
    bias: quantity("adu", ge=0) = "0 ADU"
    psf: Literal["gaussian", "kernel", "none"] = Field("gaussian", description="PSF model; 'kernel' reads psf_kernel_file.")
    psf_kernel_file: Optional[str] = Field(None, description="Text file (np.loadtxt) with a PSF kernel in pixels.")
    psf_diffraction_factor: number(gt=0, le=100) = 2.0
    exposure_mode: Literal["fixed", "auto"] = "fixed"
    color: Literal["mono", "bayer_rggb"] = Field("mono", description="Monochrome, or an RGGB Bayer mosaic.")
    qe_rgb: tuple[number(gt=0, le=1), number(gt=0, le=1), number(gt=0, le=1)] = Field(
        (0.20, 0.25, 0.15), description="Quantum efficiency behind the R, G, B filters (Bayer sensors).")
    seed: integer(ge=0) = 0

    @model_validator(mode="after")
    def _kernel_given(self) -> "Sensor":
        if self.psf == "kernel" and not self.psf_kernel_file:
            raise ValueError("sensor.psf_kernel_file: required when sensor.psf = 'kernel'")
        return self


class Jet(Section):
    """A cone of extra dust density from a surface source, fixed on the rotating nucleus."""

    latitude: Latitude = Field("0 deg", title="Latitude", description="Planetocentric latitude of the source [rad].")
    longitude: Angle = Field("0 deg", title="Longitude", description="East longitude of the source [rad].")
    opening_angle: quantity("angle", gt=0.0, le=math.pi) = Field(
        "30 deg", title="Opening angle", description="Full apex angle of the cone [rad].")
    strength: number(gt=0, le=1e3) = Field(
        0.2, title="Strength", description="Dust production in the cone relative to the isotropic coma's.")


class Coma(Section):
    """Dust coma and jets added to the rendered radiance (pipeline/render/coma.py, docs/render.md).

    The coma is optically thin, steady state (density ~ 1/r^2, brightness ~ 1/rho), set by Afrho
    (A'Hearn et al. 1984, AJ 89, 579) at the scene's heliocentric distance; the nucleus shadows it and is
    dimmed by it.
    """

    enabled: bool = Field(False, title="Coma", description="Add a dust coma (and jets) in the compose stage.")
    afrho: quantity("length", gt=0.0, sane=(1e-4, 1e4, "Afrho from 0.1 mm to 10 km (active comets: 0.1 - 100 m)")) = Field(
        "10 m", title="Afρ", description="A(0 deg)f rho [m] at the observation's heliocentric distance (A'Hearn 1984).")
    dust_albedo: number(gt=0, le=1) = Field(
        0.04, title="Dust albedo", description="Geometric albedo p of the grains (A = 4p): sets the optical depth.")
    phase_function: Literal["none", "henyey_greenstein"] = Field(
        "none", title="Phase function", description="Dust phase function, normalised to 0 deg phase.")
    hg_g: number(ge=-0.99, le=0.99) = Field(
        0.5, title="HG asymmetry g", description="Henyey-Greenstein asymmetry (> 0: forward scattering).")
    jets: list[Jet] = Field(default_factory=list, title="Jets", description="Jets rotating with the nucleus.")
    jet_method: Literal["exact", "march"] = Field(
        "exact", title="Jet integral", description="'exact': closed-form line integral through the cones; "
                                                   "'march': numba ray-march with jet_samples points per pixel.")
    jet_samples: integer(ge=8, le=4096) = Field(
        128, title="Jet samples", description="Ray-march samples per pixel through the jets (jet_method = 'march').")


class RateDistortion(Section):
    """One codec measured at several levels for rate-distortion curves."""

    codec: Codec
    levels: list[number(ge=0, le=1e6)] = Field(..., min_length=1)


class Setting(Section):
    """A codec and level."""

    codec: Codec
    level: Optional[number(ge=0, le=1e6)] = None


class Downlink(Section):
    """Data budget and link losses (see pipeline/compress/downlink.py)."""

    budget: Optional[quantity("data", gt=0)] = Field(None, description="Total downlink budget [bit]; unset: no budget.")
    priority: Literal["closest_approach", "uniform"] = "closest_approach"
    ladder: list[Setting] = Field(default_factory=list, description="Settings from best to cheapest for the budget.")
    packet_bytes: integer(ge=16, le=1_000_000) = Field(1024, description="Packet size [bytes].")
    loss: Literal["none", "independent", "gilbert_elliott"] = "none"
    loss_probability: number(ge=0, le=1) = Field(0.0, description="Independent loss probability per packet.")
    p_good_to_bad: number(ge=0, le=1) = 0.01
    p_bad_to_good: number(ge=0, le=1) = 0.3
    loss_good: number(ge=0, le=1) = 0.0
    loss_bad: number(ge=0, le=1) = 0.5
    seed: integer(ge=0) = 0

    @model_validator(mode="after")
    def _ladder_for_budget(self) -> "Downlink":
        if self.budget is not None and not self.ladder:
            raise ValueError("compression.downlink.ladder: required when a budget is set (best setting first)")
        return self


class Compression(Section):
    """Codec applied to the science frames (what is sent and passed downstream)."""

    codec: Codec = Field("png", description="Codec of the frames sent (pipeline/compress/codecs.py).")
    level: Optional[number(ge=0, le=1e6)] = Field(None, description="Codec level (see docs/compression.md); default per codec.")
    crop: bool = Field(False, description="Send only the body's box plus crop_margin.")
    crop_margin: integer(ge=0, le=4096) = Field(
        16, description="Sent window: margin around the box of the body's pixels [px] (with crop).")
    rd: list[RateDistortion] = Field(default_factory=list, description="Extra settings measured for rate-distortion.")
    downlink: Downlink = Downlink()


class Reconstruction(Section):
    """Structure-from-Motion (pycolmap), dense stereo and meshing of the received frames."""

    enabled: bool = True
    contrast: Literal["stretch", "clahe", "none"] = Field(
        "stretch", description="Monotonic contrast stretch of each frame before feature extraction.")
    body_mask: bool = Field(True, description="Keep only the body (largest bright region) in the frames given to "
                            "SIFT and dense stereo: stars and sky noise are set to 0.")
    feature_crop: bool = Field(True, description="Extract SIFT features on each frame's box around the body only "
                               "(keypoints shifted back to the full frame): the cost follows the body's size.")
    max_features: integer(ge=64, le=1_000_000) = Field(8192, description="SIFT features per frame at most.")
    peak_threshold: number(gt=0, le=1) = Field(0.002, description="SIFT peak threshold (on the stretched frame).")
    matcher: Literal["sequential", "exhaustive", "spatial"] = "sequential"
    overlap: integer(ge=1, le=1000) = Field(10, description="Sequential matching: neighbours per frame.")
    quadratic_overlap: bool = Field(True, description="Sequential matching: also frames 2^k apart.")
    mappers: list[backend_name(MAPPERS)] = Field(
        ["incremental", "prior", "known_poses"], min_length=1,
        description="Candidates computed (pipeline/reconstruct/mappers/); the chosen one is picked by observable "
                    "quality only. With a [navigation] section and no list written: ['navigation', 'known_poses'].")
    prior_sigma: Length = Field("10 m", description="Position prior sigma of the 'prior' mapper (and spatial matching).")
    pose_position_error: quantity("length", ge=0.0) = Field(
        "0 m", description="'known_poses': sigma of the camera-position error added to the simulated poses.")
    pose_angle_error: quantity("angle", ge=0.0) = Field(
        "0 deg", description="'known_poses': sigma of the attitude error (per axis) added to the simulated poses.")
    dense: backend_name(DENSE_METHODS, ("none",)) = Field(
        "sgbm", description="Dense method (pipeline/reconstruct/dense_methods/): 'auto': PatchMatch when its "
                            "measured cost fits dense_budget, else SGBM; 'patchmatch': multi-view "
                            "PatchMatch stereo (CPU, numba); 'sgbm': OpenCV semi-global matching on rectified "
                            "pairs (CPU, fast); 'colmap': COLMAP PatchMatch, needs a CUDA build (refused "
                            "without); 'none'.")
    dense_baseline: quantity("angle", gt=0.0) = Field("10 deg", description="Target view-angle change of a stereo pair.")
    dense_max_pairs: integer(ge=1, le=100_000) = Field(200, description="Stereo pairs at most (evenly spread).")
    dense_levels: list[integer(ge=0, le=4)] = Field(
        [0], min_length=1, description="Pyramid levels SGBM runs at (0: full resolution, 1: half, 2: quarter); "
                                       "the points of every level are fused.")
    dense_budget: Duration = Field(
        "600 s", description="dense = 'auto': PatchMatch when its time, measured on one view and extrapolated, "
                             "fits this; SGBM otherwise.")
    mvs_sources: integer(ge=1, le=16) = Field(4, description="PatchMatch: source views per reference view.")
    mvs_iterations: integer(ge=1, le=10) = Field(3, description="PatchMatch: propagation + refinement iterations.")
    mvs_level: integer(ge=0, le=4) = Field(
        0, description="PatchMatch: pyramid level it runs at (0: full resolution, 1: half, 2: quarter).")
    mesh: backend_name(MESHERS, ("none",)) = Field(
        "poisson", description="Mesher (pipeline/reconstruct/meshers/): 'poisson' (screened Poisson), or 'none'.")
    poisson_depth: Optional[integer(ge=5, le=14)] = Field(
        None, description="Octree depth of the Poisson reconstruction; default: cells of about two point spacings.")
    mesh_max_faces: integer(ge=1000, le=50_000_000) = Field(200_000, description="Mesh decimated (QEM) above this.")
    refine: backend_name(REFINERS, ("none",)) = Field(
        "none", title="Mesh refinement",
        description="Refiner of the stereo mesh (pipeline/reconstruct/refine/): 'photoclinometry' (shape from "
                    "shading over the frames, kept only when it predicts held-out frames better and stays near the stereo "
                    "points), or 'none'.")
    refine_frames: integer(ge=2, le=1000) = Field(
        16, title="Refinement frames", description="Photoclinometry: frames used at most (evenly spread; every "
                                                    "fourth is held out for the check).")
    refine_views: integer(ge=1, le=64) = Field(
        8, title="Views per vertex", description="Photoclinometry: observations per vertex at most (bounded memory).")
    refine_margin: number(ge=0, le=0.5) = Field(
        0.05, title="Refinement margin", description="Photoclinometry: how much lower (fraction) the held-out "
                                                      "residual must be than the stereo mesh's to keep the refinement.")
    intrinsics: Literal["known", "estimate"] = Field(
        "known", title="Camera intrinsics", description="'known': the camera (and the [optics] distortion, as "
        "COLMAP's OPENCV/FULL_OPENCV camera) is given and fixed; 'estimate': the distortion coefficients are "
        "refined by bundle adjustment from zero.")
    seed: integer(ge=0) = 0


class Optics(Section):
    """Camera optics applied to the rendered radiance in the compose stage (pipeline/render/optics.py).

    Off by default: with ``enabled = false`` the compose products and cache keys are those of a project
    without the section. Distortion is COLMAP's OPENCV model (FULL_OPENCV with k3), on normalised pinhole
    coordinates x = (u - cx) / f.
    """

    enabled: bool = Field(False, title="Camera optics", description="Apply the optics below to every frame.")
    k1: number(ge=-100, le=100) = Field(0.0, title="Radial k1", description="Brown-Conrady radial coefficient of r^2 "
                                    "(negative: barrel).")
    k2: number(ge=-1e4, le=1e4) = Field(0.0, title="Radial k2", description="Radial coefficient of r^4.")
    k3: number(ge=-1e6, le=1e6) = Field(0.0, title="Radial k3", description="Radial coefficient of r^6 (non-zero: "
                                        "the reconstruction uses COLMAP's FULL_OPENCV camera).")
    p1: number(ge=-0.1, le=0.1) = Field(0.0, title="Tangential p1", description="Decentring coefficient p1.")
    p2: number(ge=-0.1, le=0.1) = Field(0.0, title="Tangential p2", description="Decentring coefficient p2.")
    vignetting: Literal["none", "cos4", "profile"] = Field(
        "none", title="Vignetting", description="'cos4': the cos^4 law of the field angle; 'profile': the table "
        "vignetting_profile.")
    vignetting_profile: list[tuple[Angle, number(ge=0, le=1)]] = Field(
        default_factory=list, title="Vignetting profile", description="Measured relative illumination: "
        "[[field angle, value], ...] in increasing angle (linear between rows, held beyond).")
    psf_centre_sigma: quantity("pixels", ge=0, le=50) = Field(
        "0 px", title="Field PSF sigma (centre)", description="Gaussian defocus/field blur on axis [px], in "
        "quadrature with the sensor's diffraction PSF.")
    psf_edge_sigma: quantity("pixels", ge=0, le=50) = Field(
        "0 px", title="Field PSF sigma (corner)", description="Gaussian field blur at the frame corner [px].")
    psf_exponent: number(gt=0, le=8) = Field(
        2.0, title="Field PSF radial law", description="sigma(r) = centre + (corner - centre) (r / r_corner)^n.")
    glare: bool = Field(False, title="Veiling glare", description="Stray sunlight: a veil set by the point source "
                        "transmittance PST(theta_sun) = glare_pst (glare_reference_angle / theta_sun)^glare_slope.")
    glare_pst: number(ge=0, le=1) = Field(1e-6, title="Glare PST", description="Point source transmittance at the "
                                          "reference angle (focal-plane irradiance / solar irradiance).")
    glare_reference_angle: quantity("angle", gt=0) = Field(
        "10 deg", title="Glare reference angle", description="Sun off-axis angle at which glare_pst holds [rad].")
    glare_slope: number(ge=0, le=6) = Field(2.0, title="Glare slope", description="Harvey power-law slope s of "
                                            "the PST (2-3 for polished optics).")
    glare_exclusion_angle: quantity("angle", gt=0, le=math.pi) = Field(
        "40 deg", title="Glare exclusion angle", description="Sun farther off axis than this: behind the baffle, "
                                                             "no glare [rad].")
    glare_gradient: number(ge=0, le=1) = Field(0.5, title="Glare gradient", description="Veil brighter by this "
                                               "fraction at the frame edge nearest the Sun (dimmer opposite).")

    @model_validator(mode="after")
    def _profile_given(self) -> "Optics":
        if self.vignetting == "profile":
            angles = [a for a, _ in self.vignetting_profile]
            if len(angles) < 2 or any(b <= a for a, b in zip(angles, angles[1:])):
                raise ValueError("optics.vignetting_profile: expected at least 2 rows [angle, value] in increasing "
                                 "angle when vignetting = 'profile'")
        return self


NAVIGATION_MAPPERS = ("navigation", "known_poses")
"""``reconstruction.mappers`` when a project has a ``[navigation]`` section and writes no mapper list."""


class Navigation(Section):
    """What the mission knows of its cameras (star trackers, orbit determination): see pipeline/scene/navigation.py.

    A ``[navigation]`` table in the file turns it on (``enabled`` defaults to true there): the
    ``navigation`` mapper is then available (and the default), and its knowledge, not the simulated truth,
    places the reconstruction for the *mission* score. Without the table the mission knows nothing of its
    poses.
    """

    enabled: bool = Field(False, description="Use navigation knowledge (true when a [navigation] table is written).")

    attitude_sigma: quantity("angle", ge=0.0) = Field(
        "10 arcsec", description="Star-tracker attitude error per frame, sigma per camera axis [rad].")
    attitude_bias: quantity("angle", ge=0.0) = Field(
        "0 arcsec", description="Constant attitude error (tracker-camera misalignment), total sigma [rad].")
    position_sigma: quantity("length", ge=0.0) = Field(
        "1 km", description="Orbit-determination error of the spacecraft position relative to the body: one "
                            "offset for the whole fly-by, sigma per axis [m].")
    along_track_sigma: Optional[quantity("length", ge=0.0)] = Field(
        None, description="Along the relative velocity (a timing error) instead of position_sigma [m].")
    cross_track_sigma: Optional[quantity("length", ge=0.0)] = Field(
        None, description="In the B-plane (both axes) instead of position_sigma [m].")
    position_noise: quantity("length", ge=0.0) = Field(
        "0 m", description="White per-frame position error on top of the offset, sigma per axis [m].")
    seed: integer(ge=0) = 0


class Evaluation(Section):
    """Scoring of reconstructions against the truth."""

    enabled: bool = True
    tolerance: number(gt=0, le=1) = Field(0.01, description="Distance threshold tau as a fraction of the body radius.")
    sample_points: integer(ge=100, le=100_000_000) = Field(
        200_000, description="Area-uniform samples on the truth (and on the reconstructed mesh).")
    icp: bool = Field(True, description="Compute the shape score: a rigid (never scaled) ICP fit of each model to the truth.")
    visibility_raster: integer(ge=32, le=4096) = Field(
        256, description="Raster size of the occlusion and shadow tests (pixels across the body).")
    seed: integer(ge=0) = 0


class Output(Section):
    """Where results go; does not affect results themselves."""

    dir: str = cosmetic("results", "Results folder, relative to the project file.")
    allow_outside: bool = cosmetic(False, "Allow 'dir', and input files (body.shape_file, sensor.psf_kernel_file), "
                                          "outside the project folder.")
    previews: bool = Field(True, description="Write 8-bit preview images beside the science frames.")
    infobox: bool = Field(False, description="Print date and distance on previews (never on science frames).")
    report: bool = cosmetic(True, "Write report.html.")


class Study(Section):
    """Sweep axes: each axis maps a dotted field path (or a section) to a list of values."""

    mode: Literal["product", "zip"] = "product"
    axes: dict[str, list[Any]] = Field(default_factory=dict)


class ProjectModel(Section):
    """A whole validated project (SI values)."""

    schema_version: int
    project: ProjectInfo = ProjectInfo()
    body: Body
    bodies: list[BodyEntry] = Field(
        default_factory=list, title="Bodies",
        description="A multiple system: [[bodies]] tables, one primary (or [body] as the primary) and secondaries.")
    scene: Scene = Scene()
    orbit: Optional[Orbit] = None
    encounter: Optional[Encounter] = None
    sampling: Sampling
    instrument: Instrument
    pointing: Pointing = Pointing()
    render: Render = Render()
    stars: Stars = Stars()
    sensor: Sensor = Sensor()
    coma: Coma = Coma()
    compression: Compression = Compression()
    reconstruction: Reconstruction = Reconstruction()
    navigation: Navigation = Navigation()
    optics: Optics = Optics()
    evaluation: Evaluation = Evaluation()
    output: Output = Output()
    study: Study = Study()


    @model_validator(mode="before")
    @classmethod
    def _primary_from_bodies(cls, data: Any) -> Any:
        # [[bodies]] names the primary (role = 'primary') unless a [body] table is the primary; the model's
        # 'body' is always the primary as a plain Body, so every reader of model.body sees the one it knew
        if not isinstance(data, dict) or not isinstance(data.get("bodies"), list):
            return data
        entries = data["bodies"]
        if not all(isinstance(e, dict) for e in entries):
            return data  # pydantic names the bad entry
        primaries = [k for k, e in enumerate(entries) if e.get("role") == "primary"]
        if "body" in data:
            if primaries:
                raise ValueError("bodies: a primary in [[bodies]] and a [body] table: give the primary once "
                                 "([body], or role = 'primary' in [[bodies]])")
            return data
        if len(primaries) != 1:
            raise ValueError(f"bodies: expected exactly one entry with role = 'primary', found {len(primaries)}")
        primary = {k: v for k, v in entries[primaries[0]].items() if k not in BODY_ENTRY_ONLY}
        return {**data, "body": primary}

    @property
    def secondaries(self) -> list[BodyEntry]:
        """The secondaries of a multiple system, in file order (empty for one body)."""
        return [b for b in self.bodies if b.role == "secondary"]

    @property
    def all_bodies(self) -> list[Body]:
        """The primary (:attr:`body`) then the secondaries."""
        return [self.body, *self.secondaries]

    @model_validator(mode="after")
    def _bodies_consistent(self) -> "ProjectModel":
        names = [b.name for b in self.all_bodies]
        if len(set(names)) != len(names):
            raise ValueError("bodies: names must differ (" + ", ".join(names) + ")")
        for b in self.secondaries:
            if b.orbit.a * (1.0 - b.orbit.e) <= 0.5 * (self.body.diameter + b.diameter):
                raise ValueError(f"bodies ({b.name!r}): periapsis {b.orbit.a * (1 - b.orbit.e):g} m is within the "
                                 "sum of the radii: the bodies would touch")
            if b.shape == "file" and b.shape_file and b.shape_file.lower().endswith(".blend"):
                raise ValueError(f"bodies ({b.name!r}): a .blend shape file is read for the primary only")
        if self.pointing.target == "barycentre" and self.scene.kind != "flyby":
            raise ValueError("pointing.target = 'barycentre': only for fly-by scenes (scene.kind = 'flyby')")
        return self

    @model_validator(mode="after")
    def _coma_one_body(self) -> "ProjectModel":
        # the coma is cut, shadowed and dimmed by the primary's truth mesh only: refused, not silently wrong
        if self.coma.enabled and self.secondaries:
            raise ValueError("coma.enabled: the coma is modelled around one body; a multiple system "
                             "([[bodies]] secondaries) would show coma through the secondaries")
        return self

    @model_validator(mode="after")
    def _approach_outside_body(self) -> "ProjectModel":
        radius = self.body.diameter / 2.0  # volume-equivalent: every shape reaches at least this far somewhere
        if self.encounter is not None and self.encounter.distance <= radius:
            raise ValueError(f"encounter.distance = {self.encounter.distance:g} m: the closest approach is inside the "
                             f"body (volume-equivalent radius {radius:g} m); expected a distance above the radius")
        return self

    @model_validator(mode="before")
    @classmethod
    def _navigation_table_enables(cls, data: Any) -> Any:
        # a [navigation] table written without 'enabled' means "use it"; the section's default is off
        if isinstance(data, dict) and isinstance(data.get("navigation"), dict) and "enabled" not in data["navigation"]:
            data = {**data, "navigation": {**data["navigation"], "enabled": True}}
        # with navigation knowledge and no mapper list written, the navigation mapper is the default
        # (beside the known-poses bound); the images-only SfM mappers stay available by name
        nav = data.get("navigation") if isinstance(data, dict) else None
        recon = data.get("reconstruction", {}) if isinstance(data, dict) else None
        if isinstance(nav, dict) and nav.get("enabled") is True and isinstance(recon, dict) and "mappers" not in recon:
            data = {**data, "reconstruction": {**recon, "mappers": list(NAVIGATION_MAPPERS)}}
        return data

    @model_validator(mode="before")
    @classmethod
    def _states_sampling(cls, data: Any) -> Any:
        # an explicit-state scene has one frame per state: [sampling] then only sets the exposure
        if isinstance(data, dict) and isinstance(data.get("scene"), dict) and data["scene"].get("kind") == "states":
            states = data["scene"].get("states")
            sampling = data.get("sampling", {})
            if isinstance(states, list) and isinstance(sampling, dict):
                data = {**data, "sampling": {"duration": "1 s", "frames": max(1, len(states)), **sampling}}
        return data

    @model_validator(mode="after")
    def _scene_sections(self) -> "ProjectModel":
        if self.scene.kind == "flyby":
            for name in ("orbit", "encounter"):
                if getattr(self, name) is None:
                    raise ValueError(f"{name}: required field is missing (a fly-by scene needs [orbit] and [encounter])")
        elif self.scene.kind == "states" and self.sampling.frames != len(self.scene.states):
            raise ValueError(f"sampling.frames = {self.sampling.frames}: an explicit-state scene has one frame per "
                             f"state ({len(self.scene.states)})")
        return self

    @model_validator(mode="after")
    def _optics_distortion_invertible(self) -> "ProjectModel":
        if self.optics.enabled:  # a folding distortion is refused here, not in a run
            from ..render.optics import Lens, check_monotonic

            check_monotonic(Lens.from_model(self))
        return self

    @model_validator(mode="after")
    def _navigation_mappers_need_knowledge(self) -> "ProjectModel":
        names = ", ".join(n for n in self.reconstruction.mappers if MAPPERS.get(n).needs_navigation)
        if not self.navigation.enabled and names:
            raise ValueError(f"reconstruction.mappers: {names} needs navigation knowledge (a [navigation] section)")
        return self


# the form sections; [[bodies]] is an array of tables (one form per entry), not a section form
ARRAY_SECTIONS = ("bodies",)
SECTIONS = tuple(name for name in ProjectModel.model_fields if name not in ("schema_version", *ARRAY_SECTIONS))
