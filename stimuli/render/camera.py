"""Camera and light placement per frame (numpy): fixed, or following the figure horizontally with smoothing;
at a given distance and height, or framing the figure (``fill``: see framing)."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.optimize import brentq

from morphlab.stimuli.render.figure import UP, Figure, _unit
from morphlab.stimuli.render.settings import Camera

_MIN_TRAVEL = 0.3  # m: a shorter path has no direction of travel (the reference falls back to facing / world)
FRAME_MARGIN = 0.025  # framing: share of the frame height kept clear of the figure at every border
_NEAREST = 0.3  # m: framing keeps every part of the figure at least this far in front of the camera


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


def hull_points(figure: Figure) -> tuple[np.ndarray, np.ndarray]:
    """(F, 8N, 3) world positions of the corners of every part's own bounding box per frame, and (F, 8N) whether
    the part is seen: the box of a rigid part holds it in any pose, and an upright figure's top (the head) and
    bottom (the soles) lie on faces of their parts' boxes, so its projected extent is tight where it matters."""
    lo_hi = np.array([m.bounds for m in figure.meshes])  # (N, 2, 3) in part coordinates
    pick = np.array(np.meshgrid([0, 1], [0, 1], [0, 1], indexing="ij")).reshape(3, 8).T  # (8, 3): lo or hi
    corners = lo_hi[:, pick, [0, 1, 2]]  # (N, 8, 3)
    r, t = figure.poses[..., :3, :3], figure.poses[..., :3, 3]  # (F, N, 3, 3), (F, N, 3)
    world = np.einsum("fnij,nkj->fnki", r, corners) + t[:, :, None]
    seen = np.repeat(figure.visible, 8, axis=1)
    return world.reshape(figure.n_frames, -1, 3), seen


def framing(figure: Figure, cam: Camera, aspect: float) -> tuple[float, float]:
    """(distance, target height above the floor) that frame the figure for ``cam.fill``.

    The camera keeps its direction (azimuth, elevation), its field of view and its horizontal path (follow or
    fixed). The distance is the one at which the figure's tallest frame, as the perspective camera projects the
    corners of its parts' boxes (hull_points), spans ``cam.fill`` of the frame height; the target height centres
    the figure's extent over the whole movie vertically. If, so placed, any part in any frame would come nearer
    than FRAME_MARGIN (of the frame height) to a border (a fixed camera over a long walk, a figure that jumps),
    the camera moves back until it does not: the figure then fills less than ``fill``.

    Solved in the camera's own axes: moving the camera along its up axis (by s) changes no depth, so the fill
    hardly depends on s (only through the parts' different depths) and the centring hardly on the distance
    along the view (d): each is solved for the other's last value until neither moves. A camera at (d, s) is the
    one aimed from ``distance`` = d - h sin(elevation) at the point h = s / cos(elevation) above the floor, on the
    vertical through the path.

    Parameters
    ----------
    figure : Figure
    cam : Camera
        Its ``fill`` is used; its distance and target_height are not.
    aspect : float
        Frame width / height.

    Returns
    -------
    (float, float)
        The distance (m) and the target height (m above the floor), rounded to 0.1 mm.
    """
    fill = cam.fill
    if fill is None:
        raise ValueError("framing: the camera has no fill to frame the figure for")
    view = direction(reference_direction(figure, cam.reference), cam.azimuth, cam.elevation)
    ex = _unit(np.cross(UP, view))
    ey = np.cross(view, ex)
    pts, seen = hull_points(figure)
    q = (pts - targets(figure, replace(cam, target_height=0.0))[:, None])[seen]  # from the aim on the floor
    # camera coordinates as elementwise products (no BLAS: the same bits whatever its threads)
    qx, qy, qz = ((q * axis).sum(-1) for axis in (ex, ey, view))
    frame = np.repeat(np.arange(figure.n_frames), seen.sum(1))  # each seen corner's frame
    starts = np.flatnonzero(np.diff(frame, prepend=-1))  # the first corner of each frame with any seen
    tan = np.tan(np.radians(cam.fov) / 2)
    keep_y, keep_x = 1 - 2 * FRAME_MARGIN, 1 - 2 * FRAME_MARGIN / aspect  # normalised device coordinates
    nearest = float(qz.max() + _NEAREST)

    def y(d: float, s: float) -> np.ndarray:
        return (qy - s) / ((d - qz) * tan)

    def share(d: float, s: float) -> float:  # the tallest frame's height / the frame height
        v = y(d, s)
        return float((np.maximum.reduceat(v, starts) - np.minimum.reduceat(v, starts)).max() / 2)

    def centred(d: float) -> float:  # the s that puts the movie's extent in the middle (decreasing in s)
        return brentq(lambda s: y(d, s).max() + y(d, s).min(), qy.min(), qy.max(), xtol=1e-7)

    def overrun(d: float, s: float) -> float:  # > 0: a part comes nearer than FRAME_MARGIN to a border
        return float(max(np.abs(y(d, s)).max() - keep_y, np.abs(qx / ((d - qz) * tan * aspect)).max() - keep_x))

    far, s = 1e3, float(np.median(qy))
    for _ in range(50):  # two or three rounds: a walk's and a kata's s moved by 2e-6 m in the second
        last = s
        d = nearest if share(nearest, s) <= fill else brentq(lambda d: share(d, s) - fill, nearest, far,
                                                             xtol=1e-7)  # fmt: skip
        if overrun(d, s) > 0:  # back off until nothing comes near a border
            d = brentq(lambda d: overrun(d, s), d, far, xtol=1e-7)
        s = centred(d)
        if abs(s - last) < 1e-6:
            break
    el = np.radians(cam.elevation)
    h = s / np.cos(el)
    return round(float(d - h * np.sin(el)), 4), round(float(h), 4)


def placed(figure: Figure, cam: Camera, aspect: float) -> Camera:
    """The camera with the distance and target height it renders with: ``cam`` itself, or with ``fill`` the
    framing's (fill kept, so that the camera says how it was placed); ``aspect``: frame width / height."""
    if cam.fill is None:
        return cam
    distance, height = framing(figure, cam, aspect)
    return replace(cam, distance=distance, target_height=height)


def camera_poses(figure: Figure, cam: Camera) -> np.ndarray:
    """(F, 4, 4) camera pose per frame, at ``cam``'s distance and target height (of a camera with fill: placed's)."""
    target = targets(figure, cam)
    view = direction(reference_direction(figure, cam.reference), cam.azimuth, cam.elevation)
    return look_at(target + cam.distance * view, target)
