"""Dynamic angle of repose (DAOR) from backlit drum images, and the drum's Froude number.

The same analysis serves simulation snapshots and any photograph of a drum cell (GranuDrum-like):

1. :func:`render_backlit` projects spheres on the drum's end plane (x right, y up, viewed from +z)
   as a backlit gray image: transmitted light ``I = exp(-L / attenuation_m)``, L the summed chord
   length of the spheres along the viewing ray (1 = bright air, -> 0 behind powder).
2. :func:`fit_interface` binarises the image inside the drum disc (Otsu threshold unless given),
   keeps the largest connected powder region (the bed: particles stuck to the wall or flying free
   are separate blobs and are dropped), fills its holes, and takes the powder-air interface as the
   top edge of the bed in each pixel column, refined to sub-pixel by linear interpolation of the gray
   level across the threshold.  The interface's chord joins its two end points on the drum wall; a
   straight line is fitted (orthogonal least squares) to the points whose projection on the chord
   lies in its central ``central_fraction`` (default 60 %).  The angle is that line's angle to the
   horizontal (positive = rising to the right, which is the sense a counter-clockwise drum lifts).
3. :func:`daor` averages over a series of images: DAOR = mean |angle|, with its standard deviation,
   and the *cohesive index* = the standard deviation over the images of the interface height at each
   column, averaged along the interface (columns every image covers) and divided by the drum radius.

Froude number of a drum of radius R turning at Omega: ``Fr = Omega^2 R / g`` (:func:`froude`), and
the transverse-motion regimes of Mellmann (2001) as tabulated in the reference paper's Figure 2
(:func:`flow_regimes`; the bands overlap, so every band containing Fr is returned).

Images are arrays indexed ``[row, column]``, row 0 at the top, with a square pixel of ``pixel_m``
metres; the drum centre is at ``center_px = (column, row)`` in pixel units measured from the image's
top-left corner (default: the image centre) and its radius is ``radius_m``.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Sequence

import numpy as np

from robomould.dem.errors import DemInputError

__all__ = ["DrumView", "InterfaceFit", "DaorResult", "render_backlit", "otsu_threshold", "fit_interface",
           "daor", "froude", "flow_regimes", "FLOW_REGIMES", "save_interface_image"]

G_STD = 9.81
MIN_SEPARABILITY = 0.7  # Otsu's eta below this: one gray population (noise), not powder and air

# Mellmann (2001) via the reference paper's Figure 2: (name, Fr_low, Fr_high).  Lower bound
# inclusive, upper exclusive, so every Fr > 0 falls in at least one band.
FLOW_REGIMES: tuple[tuple[str, float, float], ...] = (
    ("sliding", 0.0, 1e-4),
    ("surging", 0.0, 1e-4),
    ("slumping", 1e-5, 1e-3),
    ("rolling", 1e-4, 1e-2),
    ("cascading", 1e-3, 1e-1),
    ("cataracting", 1e-1, 1.0),
    ("centrifuging", 1.0, math.inf),
)


def _positive(name: str, value, allow_zero: bool = False) -> float:
    try:
        v = float(value)
    except (TypeError, ValueError):
        raise DemInputError(f"{name} = {value!r}: must be a number") from None
    if not math.isfinite(v) or v < 0 or (v == 0 and not allow_zero):
        raise DemInputError(f"{name} = {value!r}: must be {'>= 0' if allow_zero else '> 0'} and finite")
    return v


def froude(rpm, diameter_m: float = 0.082, g: float = G_STD):
    """Fr = Omega^2 R / g with Omega = 2 pi rpm / 60, R = diameter / 2 (scalar or array of rpm)."""
    d = _positive("diameter_m", diameter_m)
    g = _positive("g", g)
    r = np.asarray(rpm, dtype=float) if not np.isscalar(rpm) else None
    if r is None:
        rpm_v = _positive("rpm", rpm, allow_zero=True)
        return (2 * math.pi * rpm_v / 60.0) ** 2 * 0.5 * d / g
    if r.size == 0 or not np.all(np.isfinite(r)) or np.any(r < 0):
        raise DemInputError(f"rpm = {rpm!r}: every speed must be a finite number >= 0")
    return (2 * np.pi * r / 60.0) ** 2 * 0.5 * d / g


def flow_regimes(fr: float) -> tuple[str, ...]:
    """Names of every regime band of the paper's Figure 2 containing ``fr`` (bands overlap)."""
    f = _positive("froude", fr)
    return tuple(name for name, lo, hi in FLOW_REGIMES if lo <= f < hi)


@dataclass(frozen=True)
class DrumView:
    """Geometry of a drum image: pixel size, drum radius (m), drum centre (column, row) in pixels."""
    pixel_m: float
    radius_m: float
    center_px: tuple[float, float] | None = None  # None -> the image centre

    def __post_init__(self):
        _positive("pixel_m", self.pixel_m)
        _positive("radius_m", self.radius_m)
        if self.center_px is not None:
            c = tuple(float(v) for v in self.center_px)
            if len(c) != 2 or not all(math.isfinite(v) for v in c):
                raise DemInputError(f"center_px = {self.center_px!r}: expected (column, row) finite numbers")

    def centre(self, shape) -> tuple[float, float]:
        if self.center_px is None:
            return 0.5 * shape[1], 0.5 * shape[0]
        return float(self.center_px[0]), float(self.center_px[1])

    def coords(self, shape) -> tuple[np.ndarray, np.ndarray]:
        """x (columns,) and y (rows,) of pixel centres in metres, origin at the drum centre, y up."""
        cx, cy = self.centre(shape)
        x = (np.arange(shape[1]) + 0.5 - cx) * self.pixel_m
        y = (cy - (np.arange(shape[0]) + 0.5)) * self.pixel_m
        return x, y


def render_backlit(positions, radii, radius_m: float, pixel_m: float = 0.2e-3,
                   attenuation_m: float | None = None, margin_px: int = 4) -> tuple[np.ndarray, DrumView]:
    """Backlit image of spheres projected along z on the x-y end plane (x right, y up).

    ``positions`` (n, 3) or (n, 2) in metres in the drum's lab frame (centre at the origin, gravity
    -y); ``radii`` scalar or (n,).  Returns the image (I in [0, 1], 1 = bright, outside the drum 0)
    and its :class:`DrumView`.  Light is attenuated over the sphere chords (Beer-Lambert) with length
    scale ``attenuation_m`` (default: the mean sphere radius, so one sphere transmits ~e^-2 at its
    centre).  Cost: one vectorised pass per pixel offset of the disc stencil, never per particle.
    """
    p = np.asarray(positions, dtype=float)
    if p.ndim != 2 or p.shape[1] not in (2, 3):
        raise DemInputError(f"positions: shape {p.shape}, expected (n, 3) or (n, 2)")
    if not np.all(np.isfinite(p)):
        raise DemInputError("positions: contain NaN or inf")
    r = np.broadcast_to(np.asarray(radii, dtype=float), (len(p),)).copy() if len(p) else np.zeros(0)
    if np.any(~np.isfinite(r)) or np.any(r <= 0):
        raise DemInputError(f"radii: every radius must be > 0 and finite (min {r.min() if len(r) else None})")
    R = _positive("radius_m", radius_m)
    pix = _positive("pixel_m", pixel_m)
    att = float(np.mean(r)) if (attenuation_m is None and len(r)) else (attenuation_m or pix)
    att = _positive("attenuation_m", att)
    n = 2 * (int(math.ceil(R / pix)) + int(margin_px))
    view = DrumView(pix, R)
    x, y = view.coords((n, n))
    depth = np.zeros((n, n))
    if len(p):
        cx, cy = view.centre((n, n))
        col = np.floor(p[:, 0] / pix + cx).astype(np.int64)   # pixel holding the sphere centre
        row = np.floor(cy - p[:, 1] / pix).astype(np.int64)
        k = int(math.ceil(r.max() / pix)) + 1
        for dr in range(-k, k + 1):
            for dc in range(-k, k + 1):
                cc, rr = col + dc, row + dr
                ok = (cc >= 0) & (cc < n) & (rr >= 0) & (rr < n)
                d2 = (x[np.clip(cc, 0, n - 1)] - p[:, 0]) ** 2 + (y[np.clip(rr, 0, n - 1)] - p[:, 1]) ** 2
                chord = 2.0 * np.sqrt(np.maximum(r * r - d2, 0.0))
                ok &= chord > 0
                np.add.at(depth, (rr[ok], cc[ok]), chord[ok])
    img = np.exp(-depth / att)
    X, Y = np.meshgrid(x, y)
    img[X * X + Y * Y > R * R] = 0.0  # the cell's rim and outside are dark in a backlit photo
    return img, view


def otsu_threshold(values: np.ndarray, bins: int = 256, with_separability: bool = False):
    """Otsu's threshold: the gray level maximising the between-class variance of a histogram.

    ``with_separability``: also return eta = between-class / total variance (1 for two clean gray
    levels, 2/pi ~ 0.64 for pure Gaussian noise).
    """
    v = np.asarray(values, dtype=float).ravel()
    lo, hi = float(v.min()), float(v.max())
    if hi <= lo:
        raise DemInputError(f"image is uniform (gray level {lo}) inside the drum: no powder-air interface")
    hist, edges = np.histogram(v, bins=bins, range=(lo, hi))
    mid = 0.5 * (edges[1:] + edges[:-1])
    w0 = np.cumsum(hist)
    w1 = w0[-1] - w0
    m0 = np.cumsum(hist * mid)
    mu0 = m0 / np.maximum(w0, 1)
    mu1 = (m0[-1] - m0) / np.maximum(w1, 1)
    between = w0 * w1 * (mu0 - mu1) ** 2
    k = int(np.argmax(between[:-1]))
    t = float(edges[1:][k])
    if not with_separability:
        return t
    total = float(np.var(v)) * len(v) ** 2
    return t, float(between[k] / total) if total > 0 else 0.0


@dataclass(frozen=True)
class InterfaceFit:
    """One image's interface (x, y in metres, drum centre origin, y up) and its straight-line fit."""
    x_m: np.ndarray
    y_m: np.ndarray
    central: np.ndarray       # bool mask of the points used in the fit
    angle_deg: float          # signed: positive rising to the right
    point_m: tuple[float, float]      # a point on the fitted line (centroid of the central points)
    direction: tuple[float, float]    # unit direction of the fitted line
    threshold: float
    columns: np.ndarray = field(repr=False, default=None)  # column index of each interface point


def _largest_component(mask: np.ndarray) -> np.ndarray:
    from scipy import ndimage
    lab, n = ndimage.label(mask)
    if n == 0:
        return mask
    sizes = np.bincount(lab.ravel())
    sizes[0] = 0
    return ndimage.binary_fill_holes(lab == int(np.argmax(sizes)))


def _check_image(image) -> np.ndarray:
    try:
        img = np.asarray(image, dtype=float)
    except (TypeError, ValueError):
        raise DemInputError("image: not a numeric array") from None
    if img.ndim == 3 and img.shape[2] in (3, 4):
        img = img[..., :3].mean(axis=2)  # RGB(A) photo -> gray
    if img.ndim != 2:
        raise DemInputError(f"image: shape {img.shape}, expected a 2-D gray image (rows, columns) or RGB")
    if min(img.shape) < 16:
        raise DemInputError(f"image: shape {img.shape}, need at least 16 x 16 pixels")
    if not np.all(np.isfinite(img)):
        raise DemInputError("image: contains NaN or inf pixels")
    return img


def fit_interface(image, view: DrumView, central_fraction: float = 0.6, threshold: float | None = None,
                  powder_dark: bool = True, rim_fraction: float = 0.97) -> InterfaceFit:
    """Extract the powder-air interface of one drum image and fit a line to its central part.

    ``powder_dark``: backlit images show the powder dark on bright air (set False for the reverse).
    Only pixels within ``rim_fraction`` of the drum radius are analysed (the cell's rim is dark in a
    photo).  ``threshold``: gray level separating powder and air (default: Otsu inside the disc).
    """
    img = _check_image(image)
    if not isinstance(view, DrumView):
        raise DemInputError(f"view: expected a DrumView, got {type(view).__name__}")
    cf = _positive("central_fraction", central_fraction)
    if cf > 1:
        raise DemInputError(f"central_fraction = {central_fraction}: must be in (0, 1]")
    if not 0 < rim_fraction <= 1:
        raise DemInputError(f"rim_fraction = {rim_fraction}: must be in (0, 1]")
    x, y = view.coords(img.shape)
    X, Y = np.meshgrid(x, y)
    inside = X * X + Y * Y <= (rim_fraction * view.radius_m) ** 2
    if inside.sum() < 100:
        raise DemInputError(f"drum view: only {int(inside.sum())} pixels inside the drum disc; check pixel_m, "
                            f"radius_m and center_px against the image shape {img.shape}")
    dark = -img if powder_dark else img  # "powder-ness" rises with opacity
    t = -threshold if (threshold is not None and powder_dark) else threshold
    if t is None:
        t, eta = otsu_threshold(dark[inside], with_separability=True)
        if eta < MIN_SEPARABILITY:
            raise DemInputError(f"image: no clear powder/air contrast inside the drum (Otsu separability "
                                f"{eta:.2f} < {MIN_SEPARABILITY}): empty or full drum, or too noisy; no "
                                "powder-air interface")
    powder = (dark >= t) & inside
    bed = _largest_component(powder)
    if bed.sum() < 0.01 * inside.sum():
        raise DemInputError("image: no powder bed found inside the drum (empty drum or wrong polarity/threshold)")
    air = inside & ~bed
    if air.sum() < 0.01 * inside.sum():
        raise DemInputError("image: no air above the powder inside the drum (full drum): no interface")

    # Top edge of the bed per column; sub-pixel by interpolating the gray level across t.
    has = bed.any(axis=0)
    cols = np.nonzero(has)[0]
    top = np.argmax(bed[:, cols], axis=0)  # first bed row from the top
    above_inside = inside[np.maximum(top - 1, 0), cols] & (top > 0)
    cols, top = cols[above_inside], top[above_inside]  # the column's top edge is air, not the rim
    if len(cols) < 10:
        raise DemInputError(f"image: interface found in only {len(cols)} pixel columns; too few to fit a line")
    g0 = dark[top - 1, cols]
    g1 = dark[top, cols]
    frac = np.clip(np.where(g1 > g0, (t - g0) / np.where(g1 > g0, g1 - g0, 1.0), 0.5), 0.0, 1.0)
    _, cy = view.centre(img.shape)
    row_c = (top - 1 + 0.5) + frac
    xi = x[cols]
    yi = (cy - row_c) * view.pixel_m

    # Keep the interface that meets the drum wall: points farther than ~2 px from the rim.
    # Chord between the interface's two end points; central fraction by projection on it.
    a = np.array([xi[0], yi[0]])
    b = np.array([xi[-1], yi[-1]])
    chord = b - a
    L = float(np.hypot(*chord))
    if L <= 0:
        raise DemInputError("image: degenerate interface (zero chord)")
    u = chord / L
    s = (xi - a[0]) * u[0] + (yi - a[1]) * u[1]
    central = np.abs(s - 0.5 * L) <= 0.5 * cf * L
    if central.sum() < 5:
        raise DemInputError(f"central_fraction = {central_fraction}: only {int(central.sum())} interface points "
                            "in the central part; too few to fit a line")
    P = np.stack([xi[central], yi[central]], axis=1)
    c = P.mean(axis=0)
    _, _, vt = np.linalg.svd(P - c, full_matrices=False)
    d = vt[0]
    if d[0] < 0:
        d = -d
    angle = math.degrees(math.atan2(d[1], d[0]))
    thr = -t if powder_dark else t
    return InterfaceFit(xi, yi, central, angle, (float(c[0]), float(c[1])), (float(d[0]), float(d[1])),
                        float(thr), cols)


@dataclass(frozen=True)
class DaorResult:
    """DAOR over a series of images: mean |angle| and its standard deviation (deg), cohesive index."""
    daor_deg: float
    daor_std_deg: float
    cohesive_index: float
    angles_deg: np.ndarray
    fits: tuple = field(repr=False, default=())


def daor(images: Sequence, view: DrumView | Sequence[DrumView], central_fraction: float = 0.6,
         threshold: float | None = None, powder_dark: bool = True) -> DaorResult:
    """DAOR and cohesive index over a series of images of one drum at one speed.

    ``view``: one :class:`DrumView` for all images (same camera) or one per image.  The cohesive
    index needs a common pixel grid, so it is computed only when every image has the same shape and
    view (NaN otherwise); with one image it is 0.
    """
    if isinstance(images, np.ndarray) and images.ndim == 2:
        images = [images]
    images = list(images)
    if not images:
        raise DemInputError("images: empty series, need at least one image")
    views = list(view) if isinstance(view, (list, tuple)) else [view] * len(images)
    if len(views) != len(images):
        raise DemInputError(f"view: {len(views)} views for {len(images)} images")
    fits = [fit_interface(im, v, central_fraction, threshold, powder_dark) for im, v in zip(images, views)]
    ang = np.array([abs(f.angle_deg) for f in fits])
    std = float(np.std(ang, ddof=1)) if len(ang) > 1 else 0.0
    ci = float("nan")
    shapes = {np.shape(_check_image(im)) for im in images}
    if len(shapes) == 1 and all(v == views[0] for v in views):
        ncol = shapes.pop()[1]
        H = np.full((len(fits), ncol), np.nan)
        for k, f in enumerate(fits):
            H[k, f.columns] = f.y_m
        common = np.all(np.isfinite(H), axis=0)
        if len(fits) == 1:
            ci = 0.0
        elif common.any():
            ci = float(np.mean(np.std(H[:, common], axis=0, ddof=1)) / views[0].radius_m)
    return DaorResult(float(np.mean(ang)), std, ci, ang, tuple(fits))


def save_interface_image(image, view: DrumView, fit: InterfaceFit, path, title: str = "") -> Path:
    """PNG of the image (mm axes) with the interface points and the fitted line over the central part."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    img = _check_image(image)
    x, y = view.coords(img.shape)
    ext = [1e3 * (x[0] - 0.5 * view.pixel_m), 1e3 * (x[-1] + 0.5 * view.pixel_m),
           1e3 * (y[-1] - 0.5 * view.pixel_m), 1e3 * (y[0] + 0.5 * view.pixel_m)]
    fig, ax = plt.subplots(figsize=(5, 5), dpi=110)
    ax.imshow(img, cmap="gray", extent=ext, origin="upper", vmin=0, vmax=max(1.0, float(img.max())))
    ax.plot(1e3 * fit.x_m, 1e3 * fit.y_m, ".", ms=1.5, color="tab:orange", label="interface")
    s = np.array([-1.0, 1.0]) * 0.5 * np.ptp(fit.x_m[fit.central]) / max(fit.direction[0], 1e-9)
    lx = fit.point_m[0] + s * fit.direction[0]
    ly = fit.point_m[1] + s * fit.direction[1]
    ax.plot(1e3 * lx, 1e3 * ly, "-", lw=2, color="tab:red", label=f"fit {fit.angle_deg:.1f} deg")
    th = np.linspace(0, 2 * np.pi, 361)
    ax.plot(1e3 * view.radius_m * np.cos(th), 1e3 * view.radius_m * np.sin(th), "-", lw=0.8, color="tab:blue")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_title(title or f"DAOR {abs(fit.angle_deg):.2f} deg")
    ax.legend(loc="upper left", fontsize=7)
    ax.set_aspect("equal")
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(p)
    plt.close(fig)
    return p
