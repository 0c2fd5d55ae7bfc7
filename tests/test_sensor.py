"""Sensor model checks: noise statistics, star electrons, PSF kernels, ADC clipping, black frames.

References: Poisson shot noise (variance = mean) plus Gaussian read noise (Janesick, *Photon Transfer*,
SPIE 2007, ch. 2); the pixel-integrated Gaussian sums to 1 over the plane.
"""

from __future__ import annotations

import math
from types import SimpleNamespace

import numpy as np
import pytest

from pipeline.render.sensor import (convolve, deposit_points, digitise, gain_e_per_adu, noisy_electrons, psf_kernel,
                                    smear_kernel)


def _sensor(**kw):
    base = dict(read_noise=5.0, dark_current=0.0, full_well=20000.0, gain="auto", bias=0.0)
    base.update(kw)
    return SimpleNamespace(**base)


def test_mean_and_variance_of_noisy_frames():
    rng = np.random.default_rng(1)
    mean = np.full((64, 64), 100.0)
    frames = np.stack([noisy_electrons(mean, _sensor(), 1.0, rng) for _ in range(20)])
    n = frames.size
    m, var = frames.mean(), frames.var(ddof=1)
    expected_var = 100.0 + 25.0
    assert abs(m - 100.0) < 3 * math.sqrt(expected_var / n)
    assert abs(var - expected_var) < 3 * expected_var * math.sqrt(2.0 / (n - 1))


def test_dark_current_and_huge_means():
    rng = np.random.default_rng(2)
    frames = noisy_electrons(np.zeros((128, 128)), _sensor(read_noise=0.0, dark_current=50.0), 2.0, rng)
    assert frames.mean() == pytest.approx(100.0, abs=3 * 10 / 128)
    huge = noisy_electrons(np.full((32, 32), 1e12), _sensor(read_noise=0.0), 1.0, rng)
    assert np.all(np.isfinite(huge)) and huge.std() == pytest.approx(1e6, rel=0.1)


@pytest.mark.parametrize("sigma", [0.3, 0.83, 2.5])
def test_star_electrons_sum_to_expected(sigma):
    image = np.zeros((48, 48))
    deposit_points(image, np.array([20.3]), np.array([17.8]), np.array([1e4]), sigma)
    assert image.sum() == pytest.approx(1e4, rel=1e-3)
    ys, xs = np.mgrid[0:48, 0:48] + 0.5
    # centroid at the sub-pixel position (pixel-centre centroids of a PSF much sharper than a pixel are
    # biased towards the pixel centre, a property of sampling)
    tol = 1e-3 if sigma > 0.5 else 0.06
    assert (image * xs).sum() / image.sum() == pytest.approx(20.3, abs=tol)
    assert (image * ys).sum() / image.sum() == pytest.approx(17.8, abs=tol)


def test_star_self_test_wrong_position_is_detected():
    image = np.zeros((48, 48))
    deposit_points(image, np.array([20.8]), np.array([17.8]), np.array([1e4]), 0.8)
    ys, xs = np.mgrid[0:48, 0:48] + 0.5
    assert abs((image * xs).sum() / image.sum() - 20.3) > 0.4


def test_odd_and_even_kernels_conserve_flux():
    image = np.zeros((31, 31))
    image[15, 15] = 1000.0
    odd = psf_kernel(0.8)
    assert odd.shape[0] % 2 == 1 and odd.sum() == pytest.approx(1.0)
    out = convolve(image, odd)
    assert out.sum() == pytest.approx(1000.0) and np.unravel_index(out.argmax(), out.shape) == (15, 15)
    even = np.ones((2, 2)) / 4.0
    out_even = convolve(image, even)
    assert out_even.sum() == pytest.approx(1000.0)
    ys, xs = np.mgrid[0:31, 0:31]
    # documented convention: an even kernel shifts the centroid by half a pixel
    assert abs((out_even * xs).sum() / 1000.0 - 15.0) == pytest.approx(0.5)


def test_smear_kernel_length_and_direction():
    k = smear_kernel(np.array([0.0, 1.0, 0.0]), 0.01, 1000.0)  # 10 px along -x
    assert k.sum() == pytest.approx(1.0)
    cols = np.nonzero(k.sum(axis=0) > 1e-6)[0]
    assert 9 <= cols.max() - cols.min() <= 12
    assert smear_kernel(np.zeros(3), 1.0, 1000.0) is None


@pytest.mark.parametrize("bits", [8, 12, 16])
def test_adc_never_wraps(bits):
    sensor = _sensor(full_well=60000.0)
    e = np.array([-500.0, 0.0, 1.0, 3e4, 6e4, 1e9])
    adu = digitise(e, sensor, bits)
    top = 2**bits - 1
    assert adu.dtype == (np.uint8 if bits <= 8 else np.uint16)
    assert adu[0] == 0 and adu[-1] == top and adu[-2] == top
    assert np.all(np.diff(adu.astype(np.int64)) >= 0)  # monotonic: no wrap-around anywhere
    assert gain_e_per_adu(sensor, bits) == pytest.approx(60000.0 / top)


def test_all_black_frame():
    rng = np.random.default_rng(3)
    e = noisy_electrons(np.zeros((16, 16)), _sensor(read_noise=0.0), 1.0, rng)
    adu = digitise(e, _sensor(bias=10.0), 12)
    assert np.all(adu == 10) and not np.isnan(e).any()


def test_bilinear_deposit_then_kernel_keeps_flux_and_centroid(tmp_path):
    from pipeline.render.sensor import deposit_bilinear, load_kernel

    (tmp_path / "k.txt").write_text("0 1 0\n1 4 1\n0 1 0\n")
    kernel = load_kernel(tmp_path / "k.txt")
    assert kernel.sum() == pytest.approx(1.0)
    img = np.zeros((32, 32))
    deposit_bilinear(img, np.array([10.3]), np.array([12.9]), np.array([500.0]))
    out = convolve(img, kernel)
    ys, xs = np.mgrid[0:32, 0:32] + 0.5
    assert out.sum() == pytest.approx(500.0)
    assert (out * xs).sum() / 500 == pytest.approx(10.3) and (out * ys).sum() / 500 == pytest.approx(12.9)
    (tmp_path / "bad.txt").write_text("1 -2\n3 4\n")
    with pytest.raises(ValueError):
        load_kernel(tmp_path / "bad.txt")


def test_bayer_factors_follow_solar_colours():
    from pipeline.render.photometry import solar_photon_flux
    from pipeline.render.sensor import bayer_factors

    inst = SimpleNamespace(quantum_efficiency=0.25)
    sensor = SimpleNamespace(qe_rgb=(0.25, 0.25, 0.25))
    f = bayer_factors((4, 4), sensor, inst, 1.5e11)
    assert f[0, 1] == pytest.approx(1.0) and f[1, 0] == pytest.approx(1.0)  # green = V with the same QE
    d = 1.5e11
    assert f[0, 0] == pytest.approx(solar_photon_flux(d, "R") / solar_photon_flux(d, "V"))
    assert f[1, 1] == pytest.approx(solar_photon_flux(d, "B") / solar_photon_flux(d, "V"))
    assert f[0, 0] > 1.0 > f[1, 1]  # the Sun is red-ish in photons: more R than B photons
