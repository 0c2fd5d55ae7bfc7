"""Radiometry from sunlight to electrons: photon fluxes, pixel reference flux, PSF width, limiting magnitude.

Constants (cited):
* Johnson V zero point F0 = 3640 Jy (Bessell 1979, PASP 91, 589; Bessell, Castelli & Plez 1998),
  fractional bandwidth dlambda/lambda = 0.16 (V: 88 nm FWHM at 550 nm); B: 4260 Jy, 0.22; R: 3080 Jy, 0.23
  (same sources), used for the colour channels of a Bayer sensor;
* apparent V magnitude of the Sun at 1 au: -26.74 (Allen's Astrophysical Quantities, 4th ed.), with the
  solar colours B-V = 0.65 and V-R = 0.52 (ibid.) for B and R;
* h = 6.62607015e-34 J s (SI, exact).

Photon flux density of a magnitude-0 source in a band: N0 = F0 * (dlambda/lambda) / h
(F_nu * dnu / (h nu) with dnu/nu = dlambda/lambda), i.e. ~8.8e10 photons s^-1 m^-2 in V.
"""

from __future__ import annotations

import math

H_PLANCK = 6.62607015e-34
JANSKY = 1e-26
AU_M = 149_597_870_700.0
BANDS = {
    "B": {"f0_jy": 4260.0, "dlambda_over_lambda": 0.22, "sun_mag": -26.74 + 0.65},
    "V": {"f0_jy": 3640.0, "dlambda_over_lambda": 0.16, "sun_mag": -26.74},
    "R": {"f0_jy": 3080.0, "dlambda_over_lambda": 0.23, "sun_mag": -26.74 - 0.52},
}


def zero_point_photon_flux(band: str = "V") -> float:
    """Photons s^-1 m^-2 from a magnitude-0 star in ``band``."""
    b = BANDS[band]
    return b["f0_jy"] * JANSKY * b["dlambda_over_lambda"] / H_PLANCK


def star_photon_flux(magnitude, band: str = "V"):
    """Photons s^-1 m^-2 from a star of the given magnitude (scalar or array)."""
    import numpy as np

    return zero_point_photon_flux(band) * np.power(10.0, -0.4 * np.asarray(magnitude, dtype=np.float64))


def solar_photon_flux(distance_m: float, band: str = "V") -> float:
    """Solar photon flux density at ``distance_m`` from the Sun [photons s^-1 m^-2] in ``band``."""
    if not distance_m > 0:
        raise ValueError(f"distance_m = {distance_m}: expected > 0")
    at_1au = zero_point_photon_flux(band) * 10.0 ** (-0.4 * BANDS[band]["sun_mag"])
    return at_1au * (AU_M / distance_m) ** 2


def aperture_area(instrument) -> float:
    """Collecting area pi (D/2)^2 [m^2] of a circular unobstructed aperture."""
    return math.pi * (0.5 * instrument.aperture) ** 2


def pixel_reference_flux(distance_m: float, instrument, band: str = "V") -> float:
    """Photons s^-1 reaching one pixel from an albedo-1 Lambertian plate facing the Sun.

    The plate's radiance is Phi/pi per steradian; a pixel sees a solid angle A_pix / f^2 and the
    aperture collects over A, so the rate is Phi * A * A_pix / (pi f^2) (independent of range).
    """
    a_pix = instrument.pixel_pitch**2
    return solar_photon_flux(distance_m, band) * aperture_area(instrument) * a_pix / (math.pi * instrument.focal_length**2)


def psf_sigma_px(instrument, diffraction_factor: float = 2.0) -> float:
    """Gaussian PSF sigma [px]: 0.45 lambda N m_d / pitch (N = f/D; 0.45 lambda N approximates the Airy core)."""
    n = instrument.focal_length / instrument.aperture
    return 0.45 * instrument.wavelength * n * diffraction_factor / instrument.pixel_pitch


def central_pixel_fraction(sigma_px: float) -> float:
    """Share of a Gaussian PSF's energy in the pixel it is centred on: erf(1/(2 sqrt2 sigma))^2."""
    return math.erf(0.5 / (math.sqrt(2.0) * sigma_px)) ** 2


def limiting_magnitude(instrument, exposure_s: float, band: str = "V", diffraction_factor: float = 2.0) -> float:
    """V magnitude whose peak pixel collects 1 electron (star centred on a pixel) in ``exposure_s``."""
    if not exposure_s > 0:
        raise ValueError(f"exposure_s = {exposure_s}: expected > 0")
    electrons_mag0 = (zero_point_photon_flux(band) * aperture_area(instrument) * instrument.quantum_efficiency
                      * exposure_s * central_pixel_fraction(psf_sigma_px(instrument, diffraction_factor)))
    return 2.5 * math.log10(electrons_mag0)
