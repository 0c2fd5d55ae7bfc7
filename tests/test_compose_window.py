"""The compose stage convolves the PSF on the render window only: the same image as the whole frame."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.render.sensor import convolve, convolve_window, psf_kernel


@pytest.mark.parametrize("sigma", [0.5, 1.2, 6.0])
@pytest.mark.parametrize("window", [(40, 30, 90, 70), (0, 0, 25, 20), (150, 100, 200, 120), (0, 0, 200, 120)])
def test_window_convolution_equals_the_whole_frame(sigma, window):
    rng = np.random.default_rng(3)
    image = np.zeros((120, 200))
    x0, y0, x1, y1 = window
    image[y0:y1, x0:x1] = rng.random((y1 - y0, x1 - x0)) * 1e4  # zero outside the window, as a cropped render
    kernel = psf_kernel(sigma)
    full, win = convolve(image, kernel), convolve_window(image, kernel, window)
    np.testing.assert_allclose(win, full, rtol=0, atol=1e-12 * full.max())


def test_no_window_is_the_whole_frame_and_an_empty_one_is_zero():
    image = np.zeros((50, 60))
    image[10, 20] = 5.0
    kernel = psf_kernel(1.0)
    np.testing.assert_array_equal(convolve_window(image, kernel, None), convolve(image, kernel))
    assert not convolve_window(np.zeros((50, 60)), kernel, (0, 0, 0, 0)).any()
