"""Compose stage: the calibrated sensor model applied to each rendered frame (see :mod:`pipeline.render.sensor`).

Per frame (one cache item each): :data:`SCIENCE` (16-bit PNG, 8-bit when ``bit_depth <= 8``; raw ADU),
:data:`EXPECTED` (noise-free expected electrons, float32, channel ``Y``) and, when ``output.previews``,
:data:`PREVIEW` (8-bit asinh stretch; the optional info box only goes here).
"""

from __future__ import annotations

import math
from pathlib import Path

from .. import report as rep
from ..stage import Stage, StageContext, section_params
from .render import FRAME_EXR, rendered_frame
from .scene import frame_arrays, star_table, truth_mesh

SCIENCE = "science.png"
EXPECTED = "expected_e.exr"
PREVIEW = "preview.png"


def science_frame(item):
    """The raw science frame [ADU] (uint8 or uint16) of a compose item entry."""
    import cv2

    return cv2.imread(str(item.file(SCIENCE)), cv2.IMREAD_UNCHANGED)


class ComposeStage(Stage):
    """Photons -> electrons -> ADU, stars, PSF, smear and noise."""

    name = "compose"
    title = "Compose (sensor model)"
    STAGE_VERSION = 4  # 3: render-noise/shot-noise ratio, limiting magnitude at the exposure used; 4: PSF on the window
    depends_on = ("scene", "render")
    item_outputs = {SCIENCE: "raw science frame [ADU], 16-bit PNG (8-bit when bit_depth <= 8)",
                    EXPECTED: "noise-free expected electrons, float32 EXR, channel Y",
                    PREVIEW: "8-bit asinh-stretched preview (with the info box when asked); when output.previews"}

    def params(self, model) -> dict:
        inst = section_params(model.instrument)
        return {"sensor": section_params(model.sensor, exclude=("psf_kernel_file",)), "instrument": inst,
                "exposure": model.sampling.exposure, "previews": model.output.previews,
                "infobox": model.output.infobox,
                # only when on: a project without a coma keeps its keys (and byte-identical products)
                **({"coma": section_params(model.coma)} if model.coma.enabled else {}),
                # only when on: a project without optics keeps its keys (and its products, byte for byte)
                **({"optics": {**section_params(model.optics), "version": _optics_version()}}
                   if model.optics.enabled else {})}

    def input_files(self, project) -> dict[str, Path]:
        """A user PSF kernel enters the key by content."""
        name = project.model.sensor.psf_kernel_file
        if project.model.sensor.psf != "kernel" or not name:
            return {}
        path = Path(name) if Path(name).is_absolute() else project.directory / name
        return {"psf_kernel": path} if path.is_file() else {}

    def items(self, ctx: StageContext) -> list[str]:
        return [f"f{k:04d}" for k in range(ctx.model.sampling.frames)]

    def prepare(self, ctx: StageContext) -> dict:
        """The scene arrays, stars and PSF kernel, loaded once per run (shared by the frames)."""
        scene = ctx.upstream["scene"]
        from ..render.optics import FrameOptics

        return {"arrays": frame_arrays(scene), "stars": star_table(scene), "kernel": self._kernel(ctx),
                "optics": FrameOptics.of(ctx.model),
                "mesh": truth_mesh(scene) if ctx.model.coma.enabled else None}  # the coma's cut at the surface

    def run_item(self, ctx: StageContext, item: str, folder: Path) -> dict:
        import cv2
        import numpy as np

        from ..render.images import read_exr_layer, write_exr
        from ..render.photometry import aperture_area, pixel_reference_flux, psf_sigma_px, star_photon_flux
        from ..render.sensor import (convolve, convolve_window, deposit_bilinear, deposit_points, digitise,
                                     noisy_electrons, psf_kernel, smear_kernel)

        m, k = ctx.model, int(item[1:])
        inst, sensor = m.instrument, m.sensor
        data = ctx.state
        a = data["arrays"]
        render_entry = ctx.upstream["render"].item(item)
        radiance, alpha = rendered_frame(render_entry, inst)
        optics, result = data["optics"], {}
        if m.coma.enabled:  # nucleus radiance -> coma (this) -> optics -> sensor; docs/render.md
            from ..render.coma import apply_coma

            radiance, coma = apply_coma(radiance, alpha, m, a, k, data["mesh"], render_entry.result.get("crop"))
            result.update(coma)
        if optics is not None:  # [optics]: vignetting, distortion resampling, glare (pipeline/render/optics.py)
            radiance, result["optics"] = optics.radiance(radiance, a["R_cam_from_icrf"][k] @ a["sun_dir"][k])
        sun_distance = float(np.linalg.norm(a["body_r_m"][k]))
        rate_per_l = math.pi * pixel_reference_flux(sun_distance, inst) * inst.quantum_efficiency
        body_rate = radiance.astype(np.float64) * rate_per_l  # e-/s per pixel
        exposure = m.sampling.exposure
        if sensor.exposure_mode == "auto":
            peak = float(body_rate.max())
            exposure = 0.8 * sensor.full_well / peak if peak > 0 else exposure
        sigma = psf_sigma_px(inst, sensor.psf_diffraction_factor) if sensor.psf == "gaussian" else 1e-6
        kernel = data["kernel"]  # loaded once per run, not per frame
        # the body is zero outside the render window: convolve that window only (same values, ~7x less work
        # at closest approach, far more for a distant body)
        window = render_entry.result.get("crop") or (None if radiance.any() else (0, 0, 0, 0))
        # distortion and glare reach past the render window, and so does the coma
        window = None if optics is not None or m.coma.enabled else window
        if sensor.psf == "gaussian":
            expected = convolve_window(body_rate * exposure, psf_kernel(sigma), window)
        elif kernel is not None:
            expected = convolve_window(body_rate * exposure, kernel, window)
        else:
            expected = body_rate * exposure
        points = np.zeros_like(expected) if kernel is not None else None  # point sources, blurred once by the kernel
        result["exposure_s"] = exposure
        samples = render_entry.result.get("samples", ctx.upstream["render"].result.get("samples"))
        if samples and peak_rate_known(body_rate):
            from ..render.job import expected_peak_electrons, render_noise_ratio

            # with the exposure used (auto: the brightest pixel at 0.8 full well), not the nominal one
            result["render_noise_ratio"] = render_noise_ratio(samples, expected_peak_electrons(m, sun_distance, exposure))
            result["render_noise_ratio_peak"] = render_noise_ratio(samples, float(body_rate.max()) * exposure)
        zoom = render_entry.result.get("zoom")
        if zoom:  # sub-pixel body: integrated flux deposited at its sub-pixel position
            px = read_exr_layer(render_entry.file(FRAME_EXR))[..., 0].astype(np.float64)
            total = px.sum()
            if total > 0:
                size = px.shape[0]
                ys, xs = np.mgrid[0:size, 0:size] + 0.5
                du, dv = (px * xs).sum() / total - size / 2, (px * ys).sum() / total - size / 2
                cu, cv = render_entry.result["body_centre_px"]
                flux = total * rate_per_l * exposure / zoom**2
                pu, pv, pe = np.array([cu + du / zoom]), np.array([cv + dv / zoom]), np.array([flux])
                if optics is not None:
                    pu, pv, pe = optics.points(pu, pv, pe)
                if points is not None:
                    deposit_bilinear(points, pu, pv, pe)
                else:
                    deposit_points(expected, pu, pv, pe, sigma)
                result["subpixel_flux_e"] = float(flux)
        stars = data["stars"]
        if stars is not None and m.stars.enabled:
            sel = stars["frame"] == k
            u, v, vmag = stars["u"][sel], stars["v"][sel], stars["v_mag"][sel]
            hidden = alpha[np.clip(v.astype(int), 0, inst.height - 1), np.clip(u.astype(int), 0, inst.width - 1)] > 0.5
            e_star = star_photon_flux(vmag) * aperture_area(inst) * inst.quantum_efficiency * exposure
            if optics is not None:  # hidden by the body at the pinhole position, drawn at the distorted one
                u, v, e_star = optics.points(u, v, e_star)
            if points is not None:
                deposit_bilinear(points, u[~hidden], v[~hidden], e_star[~hidden])
            else:
                deposit_points(expected, u[~hidden], v[~hidden], e_star[~hidden], sigma)
            result.update(stars_drawn=int((~hidden).sum()), stars_hidden=int(hidden.sum()))
        if points is not None:
            expected = expected + convolve(points, kernel)
        if optics is not None:
            expected = optics.blur(expected, result["optics"])  # the field PSF, in quadrature with the sensor's
        if sensor.color == "bayer_rggb":  # neutral surface and solar-coloured stars behind the RGGB filters
            from ..render.sensor import bayer_factors

            expected = expected * bayer_factors(expected.shape, sensor, inst, sun_distance)
            result["mosaic"] = "RGGB"
        smear = smear_kernel(a["jitter_rate_radps"][k], exposure, inst.focal_length / inst.pixel_pitch)
        if smear is not None:
            expected = convolve(expected, smear)
            result["smear_px"] = float(np.hypot(*a["jitter_rate_radps"][k][:2]) * exposure * inst.focal_length / inst.pixel_pitch)
        rng = np.random.default_rng((sensor.seed, k))
        noisy = noisy_electrons(expected, sensor, exposure, rng)
        adu = digitise(noisy, sensor, inst.bit_depth)
        cv2.imwrite(str(folder / SCIENCE), adu)
        write_exr(folder / EXPECTED, {"Y": expected.astype(np.float32)})
        if m.output.previews:
            cv2.imwrite(str(folder / PREVIEW), _preview(noisy, m, a, k))
        result.update(sum_expected_e=float(expected.sum()), peak_expected_e=float(expected.max()),
                      saturated_px=int((noisy >= sensor.full_well).sum()), max_adu=int(adu.max()))
        return result

    def _kernel(self, ctx: StageContext):
        """The user PSF kernel (``sensor.psf = 'kernel'``), else None."""
        from ..render.sensor import load_kernel

        files = self.input_files(ctx.project)
        if ctx.model.sensor.psf != "kernel":
            return None
        if "psf_kernel" not in files:
            raise FileNotFoundError(f"sensor.psf_kernel_file: {ctx.model.sensor.psf_kernel_file} not found")
        return load_kernel(files["psf_kernel"])

    def run(self, ctx: StageContext, folder: Path, items) -> dict:
        from ..render.photometry import limiting_magnitude

        results = [e.result for e in items.values()]
        m = ctx.model
        lo, hi = min(r["exposure_s"] for r in results), max(r["exposure_s"] for r in results)
        ratios = [r["render_noise_ratio"] for r in results if r.get("render_noise_ratio") is not None]
        peaks = [r["render_noise_ratio_peak"] for r in results if r.get("render_noise_ratio_peak") is not None]
        lim = [limiting_magnitude(m.instrument, e, diffraction_factor=m.sensor.psf_diffraction_factor) for e in (lo, hi)]
        optics = [r["optics"] for r in results if "optics" in r]
        extra = {"optics": _optics_summary(optics)} if optics else {}  # absent when off: the same result as before
        return {**extra, "frames": len(results), "saturated_frames": sum(1 for r in results if r["saturated_px"] > 0),
                "max_adu": max(r["max_adu"] for r in results), "bit_depth": m.instrument.bit_depth,
                "exposure_s_min": lo, "exposure_s_max": hi,
                "limiting_magnitude_v_min": lim[0], "limiting_magnitude_v_max": lim[1],
                # render noise / shot noise achieved with the exposures used (I/F = p, and the brightest pixel)
                "render_noise_ratio_max": max(ratios) if ratios else None,
                "render_noise_ratio_median": sorted(ratios)[len(ratios) // 2] if ratios else None,
                "render_noise_ratio_peak_max": max(peaks) if peaks else None,
                "render_noise_target": m.render.noise_fraction if m.render.samples == "auto" else None,
                "stars_drawn_mean": sum(r.get("stars_drawn", 0) for r in results) / len(results),
                **(_coma_summary(results) if m.coma.enabled else {})}

    def report(self, ctx: StageContext, entry) -> list[tuple[str, str]]:
        from ..render.compose_report import calibrated_vs_raw
        from ..render.images import pick_names, read_exr_layer, strip_png

        r = entry.result
        rows = [["frames", r["frames"]], ["exposure", f"{r['exposure_s_min']:.4g} - {r['exposure_s_max']:.4g} s"
                 + (" (auto: brightest pixel at 0.8 x full well)" if ctx.model.sensor.exposure_mode == "auto" else "")],
                ["limiting magnitude", _range("V = ", r.get("limiting_magnitude_v_max"), r.get("limiting_magnitude_v_min"))
                 + " at the exposures used (star centred on a pixel collects 1 e-)"],
                ["render noise / shot noise", _ratio_text(r, ctx.model.sensor.exposure_mode == "auto")],
                ["ADC", f"{r['bit_depth']} bit, max {r['max_adu']} ADU, {r['saturated_frames']} frames with saturated pixels"],
                ["stars drawn", f"{r['stars_drawn_mean']:.1f} per frame on average"]]
        if ctx.model.coma.enabled:  # what the coma added and its measured cost per frame
            from ..render.coma import report_text

            rows.append(["dust coma", report_text(ctx.model.coma, r)])
        html = rep.table(["quantity", "value"], rows)
        inst, names = ctx.model.instrument, entry.item_names()
        if names:
            picked = pick_names(names)
            html += rep.img_tag(strip_png([science_frame(entry.item(n)).astype(float) for n in picked], picked,
                                          inst.height / inst.width), "science frames")
            name = names[len(names) // 2]  # the middle frame: closest approach of a symmetric fly-by
            item, render = entry.item(name), ctx.upstream.get("render")
            radiance = rendered_frame(render.item(name), inst)[0] if render is not None else None
            html += rep.img_tag(calibrated_vs_raw(science_frame(item).astype(float), radiance,
                                                  read_exr_layer(item.file(EXPECTED), "Y"), name, inst,
                                                  ctx.model.sensor), "calibrated vs raw")
        sections = [(self.title, html)]
        if r.get("optics"):
            sections.append(("Camera optics", _optics_report(ctx.model, r["optics"])))
        return sections


def _optics_version() -> int:
    """The optics models' version (pipeline/render/optics.py), in the key only when the section is on: a
    change to those models recomputes optics frames and leaves every other project's key alone."""
    from ..render.optics import OPTICS_VERSION

    return OPTICS_VERSION


def _optics_summary(facts: list[dict]) -> dict:
    """Per-run summary of the frames' optics facts: cost per frame, glare range, unrendered pixels."""
    n = len(facts)
    pst = [f.get("glare_pst", 0.0) for f in facts]
    return {"wall_s_mean": sum(f["wall_s"] for f in facts) / n, "cpu_s_mean": sum(f["cpu_s"] for f in facts) / n,
            "glare_pst_max": max(pst), "glare_frames": sum(1 for p in pst if p > 0),
            "sun_off_axis_deg_min": min(f["sun_off_axis_deg"] for f in facts),
            "unrendered_px_max": max(f.get("unrendered_px", 0) for f in facts),
            "unrendered_frames": sum(1 for f in facts if f.get("unrendered_px", 0) > 0)}


def _optics_report(model, s: dict) -> str:
    """The report's optics section: what was applied, its measured cost per frame, and what cannot be trusted."""
    import math

    from ..render.optics import Lens, distort_points, field_sigma_map, vignetting

    opt, lens = model.optics, Lens.from_model(model)
    cu, cv = float(lens.width), float(lens.height)  # the corner pixel edge
    du, dv = distort_points([cu], [cv], lens)
    theta = math.atan(math.hypot(cu - lens.cx, cv - lens.cy) / lens.f_px)
    sigma = field_sigma_map(lens, opt)
    rows = [["distortion", f"k1 = {opt.k1:g}, k2 = {opt.k2:g}, k3 = {opt.k3:g}, p1 = {opt.p1:g}, p2 = {opt.p2:g} "
             f"(COLMAP {lens.colmap_model}); corner moved by {math.hypot(du[0] - cu, dv[0] - cv):.2f} px"
             if lens.distorted else "none"],
            ["vignetting", f"{opt.vignetting}: {float(vignetting(theta, opt.vignetting, opt.vignetting_profile)):.4f} "
             f"at the corner (field angle {math.degrees(theta):.2f} deg)" if opt.vignetting != "none" else "none"],
            ["field PSF", f"sigma {float(sigma.min()):.2f} px (centre) to {float(sigma.max()):.2f} px (corner), "
             "in quadrature with the sensor PSF" if opt.psf_edge_sigma or opt.psf_centre_sigma else "none"],
            ["veiling glare", (f"PST up to {s['glare_pst_max']:.3g} in {s['glare_frames']} frames; Sun at least "
                               f"{s['sun_off_axis_deg_min']:.1f} deg off axis (no glare beyond "
                               f"{math.degrees(opt.glare_exclusion_angle):.0f} deg)") if opt.glare else "none"],
            ["cost per frame", f"{s['wall_s_mean'] * 1e3:.1f} ms wall, {s['cpu_s_mean'] * 1e3:.1f} ms CPU (mean over "
             "the frames; the maps are built once per run)"]]
    html = rep.table(["optics", "value"], rows)
    if s["unrendered_frames"]:
        html += (f"<p class='warn'>{s['unrendered_frames']} frames have up to {s['unrendered_px_max']} pixels that see "
                 "past the rendered pinhole field while the body reaches the frame edge: they are zero (unknown), "
                 "not sky.</p>")
    return html


def _coma_summary(results):
    from ..render.coma import coma_summary

    return coma_summary(results)


def peak_rate_known(body_rate) -> bool:
    """A frame with body pixels (sub-pixel zoomed frames carry their flux apart and have none)."""
    return bool(body_rate.size) and float(body_rate.max()) > 0


def _range(prefix: str, a, b) -> str:
    if a is None or b is None:
        return "not computed (entry from an older version)"
    return f"{prefix}{a:.2f}" if abs(a - b) < 0.005 else f"{prefix}{min(a, b):.2f} - {max(a, b):.2f}"


def _ratio_text(r: dict, auto_exposure: bool) -> str:
    """The achieved render-noise/shot-noise ratio of the run, against the target of samples = 'auto'
    (planned at I/F = p for a fixed exposure, at the brightest pixel for an auto exposure)."""
    from ..render.job import RENDER_NOISE_1SPP

    if r.get("render_noise_ratio_max") is None:
        return "not computed (no frame with body pixels, or an entry from an older version)"
    text = (f"{r['render_noise_ratio_max']:.2f} at I/F = p (median frame {r['render_noise_ratio_median']:.2f}), "
            f"{r['render_noise_ratio_peak_max']:.2f} at the brightest pixel (worst frame); modelled as "
            f"{100 * RENDER_NOISE_1SPP:.1f} %/sqrt(spp) render noise against the shot noise of the exposure used")
    target = r.get("render_noise_target")
    if target is not None:
        achieved = r["render_noise_ratio_peak_max"] if auto_exposure else r["render_noise_ratio_max"]
        text += f"; target {target:g}" + (" EXCEEDED" if achieved > target * 1.001 else " met")
    return text


def _preview(noisy, model, arrays, k: int):
    """8-bit asinh-stretched preview with an optional info box (date, distance)."""
    import cv2
    import numpy as np

    from ..render.images import asinh_stretch

    if model.sensor.color == "bayer_rggb":  # white-balanced for display; the science frame stays raw
        from ..render.sensor import bayer_factors

        noisy = noisy / bayer_factors(noisy.shape, model.sensor, model.instrument,
                                      float(np.linalg.norm(arrays["body_r_m"][k])))
    img = (255 * asinh_stretch(np.maximum(noisy, 0), soft=0.05)).astype(np.uint8)
    if model.sensor.color == "bayer_rggb":
        img = cv2.cvtColor(img, cv2.COLOR_BayerBG2BGR)  # OpenCV names patterns by the second row: RGGB = "BG"
    if model.output.infobox:
        from ..timescales import astropy_time

        t = astropy_time()(arrays["tdb_jd1"][k], arrays["tdb_jd2"][k], format="jd", scale="tdb").utc.isot
        text = f"{t[:19]} UTC  d = {arrays['distance_m'][k] / 1e3:.2f} km"
        cv2.putText(img, text, (4, img.shape[0] - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.35, 255, 1, cv2.LINE_AA)
    return img
