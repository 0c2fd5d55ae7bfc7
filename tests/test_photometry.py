"""Radiometry constants and formulas (issue references: F0 = 3640 Jy, dlambda/lambda = 0.16, Sun V = -26.74).

Independent check: photon flux of a V = 0 star, N0 = F0 * 1e-26 * 0.16 / h = 8.79e9 photons s^-1 m^-2
(Bessell 1979 zero point); the thesis-style case (albedo 0.15, 2.26 au, 1 ms, 40 mm f/5.75, 3.45 um, QE 0.25)
gives ~290 electrons per pixel, the figure quoted in the render issue.
"""

import math

import pytest

from pipeline.project import load_project
from pipeline.render.photometry import (AU_M, central_pixel_fraction, limiting_magnitude, pixel_reference_flux,
                                        psf_sigma_px, solar_photon_flux, star_photon_flux, zero_point_photon_flux)

from conftest import EXAMPLES

INST = load_project(EXAMPLES / "didymos_flyby.sispo").model.instrument


def test_zero_point_and_sun():
    assert zero_point_photon_flux() == pytest.approx(3640e-26 * 0.16 / 6.62607015e-34, rel=1e-12)
    assert solar_photon_flux(AU_M) == pytest.approx(zero_point_photon_flux() * 10 ** (0.4 * 26.74), rel=1e-12)
    assert solar_photon_flux(2 * AU_M) == pytest.approx(solar_photon_flux(AU_M) / 4, rel=1e-12)
    assert star_photon_flux(5.0) == pytest.approx(zero_point_photon_flux() / 100.0, rel=1e-12)
    with pytest.raises(ValueError):
        solar_photon_flux(0.0)


def test_pixel_reference_flux_gives_about_290_electrons():
    phi = solar_photon_flux(2.26 * AU_M)
    expected = phi * math.pi * 0.02**2 * (3.45e-6) ** 2 / (math.pi * 0.23**2)
    assert pixel_reference_flux(2.26 * AU_M, INST) == pytest.approx(expected, rel=1e-12)
    electrons = pixel_reference_flux(2.26 * AU_M, INST) * 0.15 * 0.25 * 1e-3
    assert electrons == pytest.approx(290, rel=0.02)


def test_psf_and_limiting_magnitude():
    assert psf_sigma_px(INST) == pytest.approx(0.45 * 550e-9 * (0.23 / 0.04) * 2 / 3.45e-6, rel=1e-12)
    assert central_pixel_fraction(1e-6) == pytest.approx(1.0)
    assert central_pixel_fraction(100.0) == pytest.approx(1e-4 / (2 * math.pi), rel=1e-3)
    lim1 = limiting_magnitude(INST, 1e-3)
    assert limiting_magnitude(INST, 1e-1) == pytest.approx(lim1 + 5.0, rel=1e-12)  # 100x exposure = 5 mag
    # peak pixel collects exactly one electron at the limit
    sigma = psf_sigma_px(INST)
    e = star_photon_flux(lim1) * math.pi * 0.02**2 * 0.25 * 1e-3 * central_pixel_fraction(sigma)
    assert e == pytest.approx(1.0, rel=1e-9)
