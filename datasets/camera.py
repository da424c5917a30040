"""Camera model: pinhole with OpenCV's radial-tangential distortion, or an equidistant
(fisheye) lens, mounted at the centre of gravity.

Pixel coordinates follow OpenCV: x right, y down, origin at the centre of the top-left pixel.

Lens models (:data:`LENS_MODELS`):

``pinhole-radtan``
    OpenCV's ``k1 k2 p1 p2 k3`` (``cv2.projectPoints``, ``cv2.undistortPoints``).
``equidistant``
    OpenCV's ``cv2.fisheye`` model, Kalibr's ``equidistant``: a ray at angle ``theta`` from the
    optical axis lands at radius ``theta_d = theta (1 + k1 theta^2 + k2 theta^4 + k3 theta^6 +
    k4 theta^8)`` (focal length 1), ``x_px = fx theta_d cos(phi) + cx``,
    ``y_px = fy theta_d sin(phi) + cy``. Computed here in closed form (projection) and by
    Newton's method (undistortion), which agree with ``cv2.fisheye`` (tests) and, unlike it,
    say where a pixel has no ray: beyond the angle where ``theta_d`` stops growing.
"""
from dataclasses import dataclass, field

import cv2
import numpy as np

from vgraph.factors import frames

#: Lens models and the number of distortion coefficients each takes.
LENS_MODELS = {"pinhole-radtan": 5, "equidistant": 4}
#: The lens model of files and cameras that do not name one.
DEFAULT_LENS = "pinhole-radtan"


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics, lens model and mounting of one camera.

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    fx, fy, cx, cy : float
        Focal lengths and principal point, pixels.
    R_body_camera : array, shape (3, 3)
        Columns are the OpenCV camera axes (x right, y down, z optical) in body axes.
    distortion : array, shape (5,) or (4,)
        ``pinhole-radtan``: OpenCV ``k1 k2 p1 p2 k3``; ``equidistant``: ``k1 k2 k3 k4``.
        Default zeros (an ideal lens of the model).
    trim_speed_m_s : float or None
        Assumed airspeed for the paper's J1 and J2, m/s.
    lens : str
        One of :data:`LENS_MODELS`.

    Raises
    ------
    ValueError
        Unknown lens model, or a distortion of the wrong length for it.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R_body_camera: np.ndarray = field(default_factory=lambda: frames.R_BODY_CAMERA_NOSE.copy())
    distortion: np.ndarray | None = None
    trim_speed_m_s: float | None = None
    lens: str = DEFAULT_LENS

    def __post_init__(self):
        if self.lens not in LENS_MODELS:
            raise ValueError(f"unknown lens model {self.lens!r} (known: "
                             f"{', '.join(LENS_MODELS)})")
        n = LENS_MODELS[self.lens]
        d = np.zeros(n) if self.distortion is None else \
            np.array(self.distortion, dtype=float).reshape(-1)
        if d.shape != (n,):
            names = "k1 k2 p1 p2 k3" if self.lens == "pinhole-radtan" else "k1 k2 k3 k4"
            raise ValueError(f"a {self.lens} lens takes {n} distortion coefficients "
                             f"({names}), got {d.size}")
        object.__setattr__(self, "distortion", d)

    @classmethod
    def from_fov(cls, width=640, height=480, hfov_rad=np.deg2rad(60.0), lens=DEFAULT_LENS,
                 **kwargs):
        """Square-pixel camera with the principal point at the image centre.

        ``hfov_rad`` is the horizontal field of view of the ideal lens of the model (pinhole:
        ``width / 2 = f tan(hfov / 2)``; equidistant: ``width / 2 = f hfov / 2``), rad.
        """
        half = 0.5 * hfov_rad
        f = 0.5 * width / (np.tan(half) if lens == "pinhole-radtan" else half)
        return cls(width=width, height=height, fx=f, fy=f,
                   cx=0.5 * (width - 1), cy=0.5 * (height - 1), lens=lens, **kwargs)

    @property
    def K(self):
        """Intrinsic matrix, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R_body_paper(self):
        """Paper camera axes (up, right, optical) in body axes, shape (3, 3)."""
        return frames.body_from_paper(self.R_body_camera)

    @property
    def is_fisheye(self):
        """The lens is ``equidistant``."""
        return self.lens == "equidistant"

    @property
    def has_distortion(self):
        """Pixels are not the ideal pinhole projection ``f x / z + c`` (any fisheye)."""
        return self.is_fisheye or bool(np.any(self.distortion != 0.0))

    def max_ray_angle_rad(self):
        """Largest angle between a ray and the optical axis at which the lens model is one to
        one (equidistant: where ``theta_d`` stops growing; pinhole: pi/2), rad."""
        if not self.is_fisheye:
            return 0.5 * np.pi
        return _fisheye_monotone_limit(self.distortion)

    def project(self, p_camera):
        """Pixels of points given in OpenCV camera axes.

        Parameters
        ----------
        p_camera : array, shape (N, 3)
            Points relative to the camera, OpenCV camera axes, m. ``z > 0`` for points in front
            (an equidistant lens also maps points beside and behind the camera).

        Returns
        -------
        pixels : array, shape (N, 2)
            Distorted pixel coordinates ``(x_px, y_px)``; NaN for points an equidistant lens
            does not image (farther off the axis than :meth:`max_ray_angle_rad`).
        """
        p = np.asarray(p_camera, dtype=float).reshape(-1, 3)
        if self.is_fisheye:
            r = np.hypot(p[:, 0], p[:, 1])
            theta = np.arctan2(r, p[:, 2])
            theta_d = _fisheye_distort(theta, self.distortion)
            theta_d[theta >= self.max_ray_angle_rad()] = np.nan
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.where(r > 0, theta_d / r, 0.0)
            return np.column_stack([self.fx * s * p[:, 0] + self.cx,
                                    self.fy * s * p[:, 1] + self.cy])
        if not self.has_distortion:
            xn, yn = p[:, 0] / p[:, 2], p[:, 1] / p[:, 2]
            return np.column_stack([self.fx * xn + self.cx, self.fy * yn + self.cy])
        px, _ = cv2.projectPoints(p, np.zeros(3), np.zeros(3), self.K,
                                  np.asarray(self.distortion, dtype=float))
        return px.reshape(-1, 2)

    def normalise(self, pixels):
        """Undistorted normalised OpenCV coordinates of pixels.

        Parameters
        ----------
        pixels : array, shape (N, 2)
            Distorted pixel coordinates.

        Returns
        -------
        xn, yn : array, shape (N,)
            Normalised coordinates (focal length 1, x right, y down): the ray is
            ``(xn, yn, 1)``. NaN where an equidistant lens's ray is 90 deg or more off the
            axis (no such coordinates) or no ray lands on the pixel.
        """
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.is_fisheye:
            xd, yd = (px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy
            theta_d = np.hypot(xd, yd)
            theta = _fisheye_undistort(theta_d, self.distortion,
                                       min(self.max_ray_angle_rad(), 0.5 * np.pi))
            with np.errstate(invalid="ignore", divide="ignore"):
                s = np.where(theta_d > 0, np.tan(theta) / theta_d, 1.0)
            s[np.isnan(theta)] = np.nan
            return s * xd, s * yd
        if not self.has_distortion:
            return (px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy
        # The iterative criteria make undistortion exact to well below a pixel's thousandth.
        und = cv2.undistortPoints(
            px.reshape(-1, 1, 2), self.K, np.asarray(self.distortion, dtype=float), R=None,
            P=None, criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 50, 1e-12),
        ).reshape(-1, 2)
        return und[:, 0], und[:, 1]

    def in_image(self, pixels):
        """Mask of pixels inside the image, shape (N,)."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        return ((px[:, 0] >= -0.5) & (px[:, 0] <= self.width - 0.5)
                & (px[:, 1] >= -0.5) & (px[:, 1] <= self.height - 0.5))

    def ray_angle_rad(self, pixels):
        """Angle between the optical axis and each pixel's ray, shape (N,), rad (NaN where
        no ray lands; an equidistant lens's may exceed 90 deg)."""
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
        if self.is_fisheye:
            xd, yd = (px[:, 0] - self.cx) / self.fx, (px[:, 1] - self.cy) / self.fy
            return _fisheye_undistort(np.hypot(xd, yd), self.distortion,
                                      self.max_ray_angle_rad())
        xn, yn = self.normalise(px)
        return np.arctan(np.hypot(xn, yn))

    def border_pixels(self, n=65):
        """Pixels along the image's outer edge (pixel centres at integers, so the edge is at
        -0.5 and width - 0.5): ``n`` per side, shape (4 n, 2), px."""
        w, h = self.width, self.height
        s = np.linspace(0.0, 1.0, n)
        return np.concatenate([
            np.column_stack([s * w - 0.5, np.full_like(s, -0.5)]),
            np.column_stack([s * w - 0.5, np.full_like(s, h - 0.5)]),
            np.column_stack([np.full_like(s, -0.5), s * h - 0.5]),
            np.column_stack([np.full_like(s, w - 0.5), s * h - 0.5]),
        ])

    def image_ray_angle_rad(self):
        """Largest angle between the optical axis and the ray of a pixel on the image's
        border (inf if some border pixel has no ray), rad."""
        angle = self.ray_angle_rad(self.border_pixels())
        return float(np.max(angle)) if np.all(np.isfinite(angle)) else float("inf")


def _fisheye_distort(theta, k):
    """``theta_d = theta (1 + k1 theta^2 + ... + k4 theta^8)`` of ray angles ``theta`` (N,)."""
    t2 = theta * theta
    return theta * (1.0 + t2 * (k[0] + t2 * (k[1] + t2 * (k[2] + t2 * k[3]))))


def _fisheye_monotone_limit(k):
    """First angle in (0, pi] where ``d theta_d / d theta`` vanishes (pi if none), rad."""
    # d theta_d / d theta = 1 + 3 k1 s + 5 k2 s^2 + 7 k3 s^3 + 9 k4 s^4 with s = theta^2.
    coeffs = [9.0 * k[3], 7.0 * k[2], 5.0 * k[1], 3.0 * k[0], 1.0]
    while coeffs and coeffs[0] == 0.0:
        coeffs.pop(0)
    roots = np.roots(coeffs) if len(coeffs) > 1 else np.zeros(0)
    s = roots[(np.abs(roots.imag) < 1e-12) & (roots.real > 0)].real
    return float(min(np.sqrt(s.min()), np.pi)) if len(s) else float(np.pi)


def _fisheye_undistort(theta_d, k, theta_max):
    """Ray angles ``theta`` (N,) with ``_fisheye_distort(theta) = theta_d``, in
    ``[0, theta_max)``; NaN where there is none. Newton's method from ``theta = theta_d``."""
    theta_d = np.asarray(theta_d, dtype=float)
    ok = np.isfinite(theta_d)
    td = np.where(ok, theta_d, 0.0)
    theta = np.minimum(td, theta_max)
    for _ in range(30):
        t2 = theta * theta
        f = _fisheye_distort(theta, k) - td
        df = 1.0 + t2 * (3 * k[0] + t2 * (5 * k[1] + t2 * (7 * k[2] + t2 * 9 * k[3])))
        step = f / np.where(df > 0, df, np.inf)
        # Newton on an increasing function started inside stays inside after a clamp.
        theta = np.clip(theta - step, 0.0, theta_max)
        if np.all(np.abs(step) < 1e-15):
            break
    resid = np.abs(_fisheye_distort(theta, k) - td)
    ok &= (resid <= 1e-12 * np.maximum(1.0, td)) & (theta < theta_max)
    return np.where(ok, theta, np.nan)
