"""Camera and light placement per frame (numpy): fixed, or following the figure horizontally with smoothing."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d

from morphlab.stimuli.render.figure import UP, Figure, _unit
from morphlab.stimuli.render.settings import Camera

_MIN_TRAVEL = 0.3  # m: a shorter path has no direction of travel (the reference falls back to facing / world)


def reference_direction(figure: Figure, reference: str) -> np.ndarray:
    """The horizontal unit vector that azimuth 0 points to (settings.Camera.reference)."""
    travel = figure.focus[-1] - figure.focus[0]
    travel = travel - np.dot(travel, UP) * UP
    if reference == "travel" and np.linalg.norm(travel) >= _MIN_TRAVEL:
        return _unit(travel)
    if reference in ("facing", "travel") and figure.facing is not None:
        return figure.facing
    return np.array([0.0, 0.0, 1.0])


def direction(ref: np.ndarray, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit vector at an azimuth (counter-clockwise from above, from ``ref``) and elevation."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    side = np.cross(UP, ref)
    return np.cos(el) * (np.cos(az) * ref + np.sin(az) * side) + np.sin(el) * UP


def targets(figure: Figure, cam: Camera) -> np.ndarray:
    """(F, 3) the point the camera looks at in each frame."""
    path = figure.focus.copy()
    if cam.mode == "fixed":
        path[:] = 0.5 * (path.min(axis=0) + path.max(axis=0))
    elif cam.smoothing > 0:
        path = gaussian_filter1d(path, cam.smoothing * figure.fps, axis=0, mode="nearest")
    path[:, 1] = figure.floor + cam.target_height
    return path


def look_at(eye: np.ndarray, target: np.ndarray) -> np.ndarray:
    """(..., 4, 4) camera poses (OpenGL: looking along the pose's -z, y up)."""
    z = _unit(eye - target)
    x = _unit(np.cross(UP, z))
    y = np.cross(z, x)
    m = np.zeros(eye.shape[:-1] + (4, 4))
    m[..., :3, 0], m[..., :3, 1], m[..., :3, 2], m[..., :3, 3] = x, y, z, eye
    m[..., 3, 3] = 1.0
    return m


def camera_poses(figure: Figure, cam: Camera) -> np.ndarray:
    """(F, 4, 4) camera pose per frame."""
    target = targets(figure, cam)
    view = direction(reference_direction(figure, cam.reference), cam.azimuth, cam.elevation)
    return look_at(target + cam.distance * view, target)
