"""Optical flow of tracked features, in the paper's image axes."""
from dataclasses import dataclass

import numpy as np


@dataclass
class FrameFlow:
    """Measured optical flow of the features seen at one frame.

    All image quantities are in the paper's normalised image axes of the camera
    (``mu`` up, ``nu`` right, focal length 1; see :mod:`factors.frames`).

    Attributes
    ----------
    frame : int
        Frame number from ``tracks.csv``.
    t_s : float
        Time, s.
    track_id : array, shape (N,), int
    mu, nu : array, shape (N,)
        Undistorted feature positions at ``t_s``.
    mu_dot, nu_dot : array, shape (N,)
        Feature image velocities at ``t_s``, 1/s.
    """

    frame: int
    t_s: float
    track_id: np.ndarray
    mu: np.ndarray
    nu: np.ndarray
    mu_dot: np.ndarray
    nu_dot: np.ndarray

    def __len__(self):
        return len(self.mu)

    def subset(self, index):
        """The same frame restricted to features ``index`` (mask or integer array)."""
        return FrameFlow(self.frame, self.t_s, self.track_id[index], self.mu[index],
                         self.nu[index], self.mu_dot[index], self.nu_dot[index])
