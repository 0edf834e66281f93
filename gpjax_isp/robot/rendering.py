"""Postures of a MuJoCo model: the scene qpos of a robot configuration, fingertip paths,
and off-screen pictures through MuJoCo's renderer.

Pictures need an OpenGL context without a window. MuJoCo picks its backend from the
``MUJOCO_GL`` environment variable when it is first imported: ``egl`` (libEGL, e.g.
Mesa's software renderer or a GPU driver), ``osmesa`` (libOSMesa) or ``glfw`` (a
display). :func:`gpjax_isp.runtime.configure` sets ``egl`` for an entry point on a
machine without a display. Where no context can be made, :func:`render_postures` raises
:class:`RenderingUnavailable` with the reason, so a caller can skip its pictures.

Example:
    >>> camera = look_at(env.position + [0, 0, 0.05])
    >>> images = render_postures(scene.model, [scene.qpos(q) for q in path], camera)
"""

from __future__ import annotations

import copy
import os
from typing import NamedTuple

import mujoco
import numpy as np

__all__ = ["CameraView", "RenderingUnavailable", "fingertip_paths", "look_at", "posed_data", "posture_qpos",
           "render_postures"]

MARKER_RGBA = (0.85, 0.1, 0.1, 1.0)


class RenderingUnavailable(RuntimeError):
    """No off-screen OpenGL context could be made (the message says why)."""


class CameraView(NamedTuple):
    """A free camera orbiting a point (MuJoCo's ``mjvCamera``).

    Attributes:
        lookat: (3,) point looked at (m, world).
        distance: camera distance from it (m).
        azimuth: degrees about the world z-axis (0 looks along +x).
        elevation: degrees; negative looks down.
    """
    lookat: tuple
    distance: float = 0.9
    azimuth: float = 150.0
    elevation: float = -25.0


def look_at(point, distance: float = 0.9, azimuth: float = 150.0, elevation: float = -25.0) -> CameraView:
    """A :class:`CameraView` of ``point`` ((3,) m); raises ValueError for a bad point or a
    distance that is not positive."""
    point = np.asarray(point, float)
    if point.shape != (3,) or not np.all(np.isfinite(point)):
        raise ValueError(f"point must be 3 finite numbers, got shape {point.shape}")
    if not distance > 0:
        raise ValueError(f"distance must be positive, got {distance}")
    return CameraView(tuple(point.tolist()), float(distance), float(azimuth), float(elevation))


def posed_data(mj_model, qpos) -> mujoco.MjData:
    """MjData of ``mj_model`` at ``qpos`` ((nq,), MuJoCo order) after ``mj_forward``."""
    qpos = np.asarray(qpos, float)
    if qpos.shape != (mj_model.nq,):
        raise ValueError(f"qpos must have shape ({mj_model.nq},), got {qpos.shape}")
    data = mujoco.MjData(mj_model)
    data.qpos[:] = qpos
    mujoco.mj_forward(mj_model, data)
    return data


def posture_qpos(mj_model, robot, q, base=None) -> np.ndarray:
    """(nq,) qpos of ``mj_model`` with the robot at configuration q ((n,), rad, the
    optimisation variable of :mod:`gpjax_isp.robot.model`), the rest from ``base``
    (default ``mj_model.qpos0``). Works on any model that has the robot's joints, such as
    a loaded ``scene.xml``."""
    qpos = np.array(mj_model.qpos0 if base is None else base, float)
    joints = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_JOINT, j) for j in robot.joint_names]
    if min(joints) < 0:
        raise ValueError("the scene model lacks robot joints "
                         f"{[j for j, i in zip(robot.joint_names, joints) if i < 0]}")
    qpos[mj_model.jnt_qposadr[joints]] = robot.coupling @ robot.check_q(q)
    return qpos


def fingertip_paths(mj_model, robot, path) -> np.ndarray:
    """(3 (P - 1), 2, 3) line segments (m) of the three fingertip sites along a joint path
    (P, n): finger 1's P - 1 segments, then finger 2's, then finger 3's."""
    path = np.asarray(path, float)
    if len(path) < 2:
        return np.zeros((0, 2, 3))
    names = [robot.site_names[i] for i in robot.tip_index]
    sites = [mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_SITE, s) for s in names]
    data = mujoco.MjData(mj_model)
    tips = np.empty((len(path), len(sites), 3))
    for k, q in enumerate(path):
        data.qpos[:] = posture_qpos(mj_model, robot, q)
        mujoco.mj_kinematics(mj_model, data)
        tips[k] = data.site_xpos[sites]
    return np.concatenate([np.stack([tips[:-1, s], tips[1:, s]], axis=1) for s in range(len(sites))])


def _check_size(value, name: str) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or not 16 <= value <= 4096:
        raise ValueError(f"{name} must be an int in [16, 4096] pixels, got {value!r}")
    return int(value)


def _add_markers(scene, points, radius: float) -> None:
    for p in points[: max(scene.maxgeom - scene.ngeom, 0)]:
        mujoco.mjv_initGeom(scene.geoms[scene.ngeom], mujoco.mjtGeom.mjGEOM_SPHERE, np.array([radius, 0.0, 0.0]),
                            np.asarray(p, float), np.eye(3).reshape(-1), np.asarray(MARKER_RGBA, np.float32))
        scene.geoms[scene.ngeom].emission = 0.6  # lit or in shadow, a marker stays visible
        scene.ngeom += 1


def _renderer(mj_model, width: int, height: int):
    model = mj_model
    if width > mj_model.vis.global_.offwidth or height > mj_model.vis.global_.offheight:
        model = copy.copy(mj_model)  # a larger off-screen buffer without touching the caller's model
        model.vis.global_.offwidth = max(width, mj_model.vis.global_.offwidth)
        model.vis.global_.offheight = max(height, mj_model.vis.global_.offheight)
    try:
        return mujoco.Renderer(model, height, width)
    except Exception as err:  # GLFW, EGL and OSMesa fail with their own exception types
        backend = os.environ.get("MUJOCO_GL", "(unset: glfw)")
        raise RenderingUnavailable(f"no OpenGL context for off-screen pictures (MUJOCO_GL={backend}): "
                                   f"{type(err).__name__}: {err}. Set MUJOCO_GL=egl or osmesa before MuJoCo is "
                                   "imported (needs libEGL or libOSMesa).") from None


def render_postures(mj_model, qpos_rows, camera: CameraView, *, width: int = 640, height: int = 480,
                    markers=None, marker_radius: float = 0.005) -> np.ndarray:
    """Pictures of ``mj_model`` at each qpos, seen by one camera.

    Args:
        mj_model: a MuJoCo model (e.g. ``Scene.model`` or a loaded ``scene.xml``).
        qpos_rows: (N, nq) MuJoCo qpos, one picture each (see :func:`posture_qpos`).
        camera: a :class:`CameraView`.
        width, height: picture size in pixels.
        markers: optional (M, 3) world points drawn as red spheres of ``marker_radius`` (m),
            e.g. the contacts.

    Returns:
        (N, height, width, 3) uint8 RGB.

    Raises:
        ValueError: for bad sizes, qpos rows or markers (before any rendering).
        RenderingUnavailable: where no off-screen OpenGL context can be made.
    """
    width, height = _check_size(width, "width"), _check_size(height, "height")
    rows = np.asarray(qpos_rows, float)
    if rows.ndim != 2 or rows.shape[1] != mj_model.nq or not np.all(np.isfinite(rows)):
        raise ValueError(f"qpos_rows must be finite with shape (N, {mj_model.nq}), got {rows.shape}")
    marks = np.zeros((0, 3)) if markers is None else np.asarray(markers, float).reshape(-1, 3)
    if not np.all(np.isfinite(marks)):
        raise ValueError("markers must be finite (M, 3) points")
    if not isinstance(camera, CameraView):
        raise TypeError(f"camera must be a CameraView (see look_at), got {type(camera).__name__}")
    cam = mujoco.MjvCamera()
    cam.lookat[:] = camera.lookat
    cam.distance, cam.azimuth, cam.elevation = camera.distance, camera.azimuth, camera.elevation
    renderer = _renderer(mj_model, width, height)
    data = mujoco.MjData(mj_model)
    images = np.empty((len(rows), height, width, 3), np.uint8)
    try:
        for k, qpos in enumerate(rows):
            data.qpos[:] = qpos
            mujoco.mj_forward(mj_model, data)
            renderer.update_scene(data, camera=cam)
            _add_markers(renderer.scene, marks, marker_radius)
            images[k] = renderer.render()
    finally:
        renderer.close()
    return images
