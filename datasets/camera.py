"""Pinhole camera with OpenCV lens distortion, mounted at the centre of gravity.

Pixel coordinates follow OpenCV: x right, y down, origin at the centre of the top-left pixel.
"""
from dataclasses import dataclass, field

import cv2
import numpy as np

from vgraph.factors import frames


@dataclass(frozen=True)
class CameraModel:
    """Intrinsics, distortion and mounting of one camera.

    Attributes
    ----------
    width, height : int
        Image size, pixels.
    fx, fy, cx, cy : float
        Focal lengths and principal point, pixels.
    R_body_camera : array, shape (3, 3)
        Columns are the OpenCV camera axes (x right, y down, z optical) in body axes.
    distortion : array, shape (5,)
        OpenCV ``k1 k2 p1 p2 k3``; zeros for an ideal lens.
    trim_speed_m_s : float or None
        Assumed airspeed for the paper's J1 and J2, m/s.
    """

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float
    R_body_camera: np.ndarray = field(default_factory=lambda: frames.R_BODY_CAMERA_NOSE.copy())
    distortion: np.ndarray = field(default_factory=lambda: np.zeros(5))
    trim_speed_m_s: float | None = None

    @classmethod
    def from_fov(cls, width=640, height=480, hfov_rad=np.deg2rad(60.0), **kwargs):
        """Square-pixel camera with the principal point at the image centre."""
        f = 0.5 * width / np.tan(0.5 * hfov_rad)
        return cls(width=width, height=height, fx=f, fy=f,
                   cx=0.5 * (width - 1), cy=0.5 * (height - 1), **kwargs)

    @property
    def K(self):
        """Intrinsic matrix, shape (3, 3)."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @property
    def R_body_paper(self):
        """Paper camera axes (up, right, optical) in body axes, shape (3, 3)."""
        return frames.body_from_paper(self.R_body_camera)

    @property
    def has_distortion(self):
        return bool(np.any(np.asarray(self.distortion) != 0.0))

    def project(self, p_camera):
        """Pixels of points given in OpenCV camera axes.

        Parameters
        ----------
        p_camera : array, shape (N, 3)
            Points relative to the camera, OpenCV camera axes, m. ``z > 0`` for points in front.

        Returns
        -------
        pixels : array, shape (N, 2)
            Distorted pixel coordinates ``(x_px, y_px)``.
        """
        p = np.asarray(p_camera, dtype=float).reshape(-1, 3)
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
            Normalised coordinates (focal length 1, x right, y down).
        """
        px = np.asarray(pixels, dtype=float).reshape(-1, 2)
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
