"""DAOR image analysis against synthetic drum images whose interface is known exactly, and the
drum's Froude number against Fr = Omega^2 R / g."""
import math

import numpy as np
import pytest

from robomould.dem.daor import (DrumView, daor, fit_interface, flow_regimes, froude, render_backlit,
                      save_interface_image)
from robomould.dem.errors import DemInputError

R = 0.041        # GranuDrum cell radius (82 mm diameter)
PIX = 0.2e-3     # 0.2 mm pixels


def synthetic(surface, noise=0.0, stuck=(), seed=0, ss=4, contrast=0.85):
    """Backlit image of a drum whose powder fills y < surface(x); anti-aliased by ss x ss supersampling.

    ``stuck``: (x, y, r) discs of powder (particles stuck to the wall); ``noise``: gray-level std.
    """
    n = 2 * (int(math.ceil(R / PIX)) + 4)
    view = DrumView(PIX, R)
    x, y = view.coords((n, n))
    cov = np.zeros((n, n))
    off = (np.arange(ss) + 0.5) / ss - 0.5
    for ox in off:
        for oy in off:
            X, Y = np.meshgrid(x + ox * PIX, y + oy * PIX)
            powder = Y < surface(X)
            for sx, sy, sr in stuck:
                powder |= (X - sx) ** 2 + (Y - sy) ** 2 < sr ** 2
            cov += powder
    img = 1.0 - contrast * cov / ss ** 2
    X, Y = np.meshgrid(x, y)
    img[X * X + Y * Y > R * R] = 0.0
    if noise:
        img = img + np.random.default_rng(seed).normal(0.0, noise, img.shape)
    return img, view


def line(angle_deg, offset=0.0):
    t = math.tan(math.radians(angle_deg))
    return lambda X: t * X + offset


@pytest.mark.parametrize("angle, offset", [(5.0, 0.0), (22.0, -0.008), (38.0, 0.006), (55.0, 0.0),
                                           (-30.0, 0.0)])
def test_straight_interface_angle(angle, offset):
    img, view = synthetic(line(angle, offset))
    fit = fit_interface(img, view)
    assert abs(fit.angle_deg - angle) < 0.5
    # the interface points lie on the exact line (sub-pixel edge), not just its angle
    t = math.tan(math.radians(angle))
    resid = fit.y_m - (t * fit.x_m + offset)
    assert np.median(np.abs(resid[fit.central])) < 0.25 * PIX


def s_shape(angle_deg, s0=0.4, amp=1.0):
    """Straight at angle_deg near the centre, curling up at the right end and down at the left (S)."""
    t = math.tan(math.radians(angle_deg))
    return lambda X: t * X + amp * R * np.sign(X) * np.maximum(np.abs(X) / R - s0, 0.0) ** 2


def test_s_shape_central_angle():
    img, view = synthetic(s_shape(35.0))
    assert abs(fit_interface(img, view).angle_deg - 35.0) < 0.5
    # the central window is what makes this work: a fit over the whole chord is pulled off by > 1 deg
    assert abs(fit_interface(img, view, central_fraction=1.0).angle_deg - 35.0) > 1.0


def test_noise_and_particles_stuck_to_wall():
    stuck = [(0.0, 0.037, 2.0e-3), (-0.030, 0.026, 1.5e-3), (0.012, 0.0375, 1.0e-3)]
    img, view = synthetic(line(30.0), noise=0.15, stuck=stuck, seed=3)
    fit = fit_interface(img, view)
    assert abs(fit.angle_deg - 30.0) < 0.5
    # the stuck particles are not part of the interface
    assert fit.y_m.max() < math.tan(math.radians(30.0)) * R + 1e-3


def test_rendered_particles_below_known_plane():
    """The simulation path: spheres below a plane at 33 deg, rendered, analysed.

    Ten layers across the cell width, each a hexagonal sheet with its own random rotation and
    offset (a single lattice would cut the plane in a coherent staircase).
    """
    t = math.tan(math.radians(33.0))
    d = 2.0e-3
    rng = np.random.default_rng(7)
    i, j = np.meshgrid(np.arange(-30, 31), np.arange(-30, 31))
    u = ((i + 0.5 * (j % 2)) * d).ravel()
    w = (j * d * math.sqrt(3) / 2).ravel()
    layers = []
    for z in np.linspace(-0.009, 0.009, 10):
        a = rng.uniform(0, math.pi)
        px = math.cos(a) * u - math.sin(a) * w + rng.uniform(0, d)
        py = math.sin(a) * u + math.cos(a) * w + rng.uniform(0, d)
        keep = (px ** 2 + py ** 2 < (R - 1e-3) ** 2) & (py + 1e-3 < t * px)
        layers.append(np.stack([px[keep], py[keep], np.full(keep.sum(), z)], axis=1))
    pos = np.concatenate(layers)
    img, view = render_backlit(pos, 1e-3, R, PIX)
    assert img.shape[0] == img.shape[1] and view.pixel_m == PIX
    assert abs(fit_interface(img, view).angle_deg - 33.0) < 0.5


def test_series_mean_std_and_cohesive_index():
    angles = [29.0, 31.0, 30.0, 30.5, 29.5]
    res = daor([synthetic(line(a))[0] for a in angles], DrumView(PIX, R))
    assert abs(res.daor_deg - np.mean(angles)) < 0.2
    assert abs(res.daor_std_deg - np.std(angles, ddof=1)) < 0.2
    # cohesive index: interfaces shifted by known heights h_k -> mean over columns of std_k = std(h)
    h = np.array([-1.5e-3, 0.0, 1.0e-3, 2.0e-3, -0.5e-3])
    res = daor([synthetic(line(30.0, hk))[0] for hk in h], DrumView(PIX, R))
    assert res.cohesive_index == pytest.approx(np.std(h, ddof=1) / R, rel=0.05)
    assert res.daor_std_deg < 0.2
    one = daor(synthetic(line(30.0))[0], DrumView(PIX, R))
    assert one.cohesive_index == 0.0 and one.daor_std_deg == 0.0


def test_polarity_and_off_centre_view():
    img, view = synthetic(line(25.0))
    inv = 1.0 - img
    assert abs(fit_interface(inv, view, powder_dark=False).angle_deg - 25.0) < 0.5
    # the same drum placed in a larger photo, off the image centre
    big = np.zeros((img.shape[0] + 40, img.shape[1] + 70))
    big[10:10 + img.shape[0], 50:50 + img.shape[1]] = img
    v2 = DrumView(PIX, R, center_px=(50 + img.shape[1] / 2, 10 + img.shape[0] / 2))
    assert abs(fit_interface(big, v2).angle_deg - 25.0) < 0.5


def test_saves_image_with_fit(tmp_path):
    img, view = synthetic(line(30.0))
    p = save_interface_image(img, view, fit_interface(img, view), tmp_path / "daor_15rpm.png")
    assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_froude_numbers_of_the_82mm_drum():
    fr = froude([4, 15, 35], diameter_m=0.082)
    assert fr == pytest.approx([7.3e-4, 1.03e-2, 5.6e-2], rel=0.01)
    # Fr = Omega^2 R / g checked by hand at 15 rpm: (pi/2)^2 * 0.041 / 9.81
    assert froude(15.0, 0.082) == pytest.approx((math.pi / 2) ** 2 * 0.041 / 9.81, rel=1e-12)
    # the paper's printed values (0.0144, 0.0820, 1.1016) do not follow its own formula
    assert not np.allclose(fr, [0.0144, 0.0820, 1.1016], rtol=0.5)


def test_flow_regimes_overlapping_bands():
    assert flow_regimes(froude(4, 0.082)) == ("slumping", "rolling")
    assert flow_regimes(froude(15, 0.082)) == ("cascading",)
    assert flow_regimes(froude(35, 0.082)) == ("cascading",)
    assert flow_regimes(5e-5) == ("sliding", "surging", "slumping")
    assert flow_regimes(0.5) == ("cataracting",)
    assert flow_regimes(1.0) == ("centrifuging",)
    for fr in np.logspace(-7, 1, 50):  # no gaps between the bands
        assert flow_regimes(fr)


@pytest.mark.parametrize("call, words", [
    (lambda: froude(-4), "rpm"),
    (lambda: froude([4, -1]), "rpm"),
    (lambda: froude(4, diameter_m=0), "diameter_m"),
    (lambda: flow_regimes(-1e-3), "froude"),
    (lambda: DrumView(0.0, R), "pixel_m"),
    (lambda: DrumView(PIX, -1), "radius_m"),
    (lambda: fit_interface(np.zeros(100), DrumView(PIX, R)), "2-D"),
    (lambda: fit_interface(np.full((50, 50), np.nan), DrumView(PIX, R)), "NaN"),
    (lambda: fit_interface(np.ones((420, 420)), DrumView(PIX, R)), "uniform"),
    (lambda: fit_interface(synthetic(line(30))[0], DrumView(PIX, R), central_fraction=1.5),
     "central_fraction"),
    (lambda: fit_interface(synthetic(line(30))[0], DrumView(PIX, R), central_fraction=0), "central_fraction"),
    (lambda: fit_interface(synthetic(line(30))[0], "view"), "DrumView"),
    (lambda: fit_interface(synthetic(line(30))[0], DrumView(PIX, R, center_px=(-5000, -5000))),
     "pixels inside"),
    (lambda: fit_interface(synthetic(lambda X: X * 0 + 0.05)[0], DrumView(PIX, R)), "no powder-air interface"),
    (lambda: fit_interface(synthetic(lambda X: X * 0 + 0.05, noise=0.1)[0], DrumView(PIX, R)), "interface"),
    (lambda: daor([], DrumView(PIX, R)), "empty"),
    (lambda: render_backlit(np.zeros((5, 4)), 1e-3, R), "positions"),
    (lambda: render_backlit(np.zeros((5, 3)), -1e-3, R), "radii"),
    (lambda: render_backlit(np.zeros((5, 3)), 1e-3, R, pixel_m=0), "pixel_m"),
])
def test_bad_input_clear_error(call, words):
    with pytest.raises(DemInputError, match=words):
        call()
