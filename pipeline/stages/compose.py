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
                **({"coma": section_params(model.coma)} if model.coma.enabled else {})}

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
        return {"arrays": frame_arrays(scene), "stars": star_table(scene), "kernel": self._kernel(ctx),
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
        coma = {}
        if m.coma.enabled:  # nucleus radiance -> coma (this) -> optics -> sensor; docs/render.md
            from ..render.coma import apply_coma

            radiance, coma = apply_coma(radiance, alpha, m, a, k, data["mesh"], render_entry.result.get("crop"))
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
        window = None if coma else window  # the coma fills the frame
        if sensor.psf == "gaussian":
            expected = convolve_window(body_rate * exposure, psf_kernel(sigma), window)
        elif kernel is not None:
            expected = convolve_window(body_rate * exposure, kernel, window)
        else:
            expected = body_rate * exposure
        points = np.zeros_like(expected) if kernel is not None else None  # point sources, blurred once by the kernel
        result: dict = {"exposure_s": exposure, **coma}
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
            if points is not None:
                deposit_bilinear(points, u[~hidden], v[~hidden], e_star[~hidden])
            else:
                deposit_points(expected, u[~hidden], v[~hidden], e_star[~hidden], sigma)
            result.update(stars_drawn=int((~hidden).sum()), stars_hidden=int(hidden.sum()))
        if points is not None:
            expected = expected + convolve(points, kernel)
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
        return {"frames": len(results), "saturated_frames": sum(1 for r in results if r["saturated_px"] > 0),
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
        return [(self.title, html)]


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
