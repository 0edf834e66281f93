"""Off-screen pictures of a scene (MuJoCo's renderer): postures change the picture,
contacts are drawn, bad input is refused before any rendering, and a missing OpenGL
context is one clear error. The picture tests skip where no off-screen context exists
(the error is tested apart)."""

import mujoco
import numpy as np
import pytest

from gpjax_isp.robot import rendering
from gpjax_isp.robot.model import load_robot
from gpjax_isp.robot.scene import Primitive, build_scene


@pytest.fixture(scope="module")
def scene():
    return build_scene([Primitive("sphere", (0.04,), pos=(0.0, 0.0, 0.04))], pos=(0.6, 0.1, 0.0))


def pictures(scene, qs, **kwargs):
    camera = rendering.look_at((0.6, 0.1, 0.1), distance=0.9)
    rows = [rendering.posture_qpos(scene.model, scene.robot, q) for q in qs]
    try:
        return rendering.render_postures(scene.model, rows, camera, **kwargs)
    except rendering.RenderingUnavailable as err:
        pytest.skip(f"no off-screen OpenGL here: {err}")


def test_postures_and_markers_change_the_picture(scene):
    robot = load_robot()
    bent = np.array(robot.q_home, float)
    bent[1] += 0.5
    images = pictures(scene, [robot.q_home, bent], width=160, height=120)
    assert images.shape == (2, 120, 160, 3) and images.dtype == np.uint8
    assert images.std() > 5  # not a blank frame
    assert np.abs(images[0].astype(int) - images[1]).mean() > 0.5  # the arm moved
    marked = pictures(scene, [robot.q_home], width=160, height=120, markers=[[0.6, 0.1, 0.1]],
                      marker_radius=0.02)[0]

    def red(image):
        r, g, b = np.moveaxis(image.astype(int), -1, 0)
        return int(np.sum((r > 120) & (r > g + 60) & (r > b + 60)))

    assert red(marked) > red(images[0]) + 20  # a red ball where the marker is
    big = pictures(scene, [robot.q_home], width=800, height=64)  # beyond the model's 640 x 480 buffer
    assert big.shape == (1, 64, 800, 3) and scene.model.vis.global_.offwidth == 640  # the model untouched


def test_bad_input_is_refused_before_rendering(scene, monkeypatch):
    def no_renderer(*_, **__):
        raise AssertionError("rendered despite bad input")

    monkeypatch.setattr(mujoco, "Renderer", no_renderer)
    camera = rendering.look_at((0.6, 0.1, 0.1))
    qpos = scene.model.qpos0[None]
    for kwargs, match in (({"width": 8}, "width"), ({"height": 1.5}, "height"),
                          ({"markers": [[np.nan, 0, 0]]}, "markers")):
        with pytest.raises(ValueError, match=match):
            rendering.render_postures(scene.model, qpos, camera, **kwargs)
    with pytest.raises(ValueError, match="qpos_rows"):
        rendering.render_postures(scene.model, qpos[:, :3], camera)
    with pytest.raises(TypeError, match="camera"):
        rendering.render_postures(scene.model, qpos, (0.6, 0.1, 0.1))
    for bad in ((0, 0), (0, 0, np.inf)):
        with pytest.raises(ValueError, match="point"):
            rendering.look_at(bad)
    with pytest.raises(ValueError, match="distance"):
        rendering.look_at((0, 0, 0), distance=0.0)


def test_no_opengl_is_one_clear_error(scene, monkeypatch):
    class NoContext(Exception):
        pass

    def failing(*_, **__):
        raise NoContext("eglInitialize failed")

    monkeypatch.setattr(mujoco, "Renderer", failing)
    monkeypatch.setenv("MUJOCO_GL", "egl")
    with pytest.raises(rendering.RenderingUnavailable, match=r"MUJOCO_GL=egl.*eglInitialize failed.*osmesa"):
        rendering.render_postures(scene.model, scene.model.qpos0[None], rendering.look_at((0.6, 0.1, 0.1)))


def test_headless_gl_sets_egl_only_without_a_display(monkeypatch):
    import sys

    from gpjax_isp.runtime import headless_gl

    for var in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(var, raising=False)
    headless_gl()  # MuJoCo is imported here already: too late to choose, nothing is set
    assert "MUJOCO_GL" not in __import__("os").environ
    monkeypatch.delitem(sys.modules, "mujoco")
    monkeypatch.setenv("DISPLAY", ":0")
    headless_gl()
    assert "MUJOCO_GL" not in __import__("os").environ
    monkeypatch.delenv("DISPLAY")
    headless_gl()
    import ctypes.util

    found = [b for b, lib in (("egl", "EGL"), ("osmesa", "OSMesa")) if ctypes.util.find_library(lib)]
    expected = found[0] if found and sys.platform.startswith("linux") else None
    assert __import__("os").environ.get("MUJOCO_GL") == expected  # never a backend whose library is missing
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.setattr(ctypes.util, "find_library", lambda name: None)
    headless_gl()
    assert "MUJOCO_GL" not in __import__("os").environ
