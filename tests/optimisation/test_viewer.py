"""The browser viewer (``gpisp view``): folders read by load_run, and what build_scene adds
to a viser server's scene and GUI, checked through viser's API without a browser (one slow
test opens the page in headless Chromium where one is installed)."""

import io
import json
import os
import re
import shutil
import subprocess
import sys
import textwrap
import time

import numpy as np
import pytest

from gpjax_isp.optimisation import cli
from gpjax_isp.optimisation import viewer

OBJECT_POS = np.array([0.6, 0.05, 0.0])
CENTRE = OBJECT_POS + np.array([0.0, 0.0, 0.04])
STD_MM = {1: (1.0, 20.0), 2: (2.0, 10.0)}   # std range of each grasp's belief mesh, mm
PLANNED_STEPS, EXECUTED_STEPS = 5, 7


def write_belief(path, std_mm_range, centre=CENTRE):
    """An icosphere belief mesh (r = 4 cm) whose vertex std runs linearly over the range."""
    import trimesh

    from gpjax_isp.geometry.meshing import SurfaceMesh, variance_colors
    from gpjax_isp.io.meshes import export_mesh

    sphere = trimesh.creation.icosphere(subdivisions=2, radius=0.04)
    std = np.linspace(*std_mm_range, len(sphere.vertices)) / 1e3
    variance = std ** 2
    mesh = SurfaceMesh(vertices=np.asarray(sphere.vertices) + centre, faces=np.asarray(sphere.faces),
                       normals=np.asarray(sphere.vertex_normals), variance=variance,
                       colors=variance_colors(variance))
    export_mesh(mesh, path)
    return mesh


def contact_data():
    directions = np.array([[1.0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]])
    return CENTRE + 0.04 * directions, directions


@pytest.fixture(scope="module")
def explore_dir(tmp_path_factory):
    """A synthetic ``gpisp explore`` folder: grasps 1 and 2, each with a belief mesh and
    robot paths around the home posture; grasp 2 also with a saved belief (3 contacts)."""
    from gpjax_isp import GPISP
    from gpjax_isp.model_files import save_model
    from gpjax_isp.robot.scene import Primitive, build_scene

    out = tmp_path_factory.mktemp("explore")
    scene = build_scene([Primitive("cylinder", (0.03, 0.04), pos=(0, 0, 0.04))], pos=OBJECT_POS)
    (out / "scene.xml").write_text(scene.to_xml())
    home = scene.robot.q_home
    paths = {}
    for g in (1, 2):
        write_belief(out / f"belief_{g:02d}.ply", STD_MM[g])
        flex = np.linspace(0.0, 0.4, EXECUTED_STEPS)[:, None]
        executed = np.tile(home, (EXECUTED_STEPS, 1))
        executed[:, scene.robot.layout.flexion] += flex
        paths[f"planned_{g:02d}"] = np.tile(home, (PLANNED_STEPS, 1))
        paths[f"executed_{g:02d}"] = executed
    np.savez(out / "trajectories.npz", **paths)
    points, normals = contact_data()
    save_model(out / "belief_02.npz", GPISP.fit(points, normals, width=0.03, bias=0.05, hyperparameters="rule"))
    (out / "metrics.csv").write_text("run,grasp,eps,omega,reason\n0,1,0.8,0.001,object\n0,2,0.7,0.0009,object\n")
    return out, len(scene.robot_geom_ids)


@pytest.fixture(scope="module")
def explore_scene(explore_dir):
    viser = pytest.importorskip("viser")
    server = viser.ViserServer(port=0, verbose=False)
    run = viewer.load_run(explore_dir[0])
    yield run, viewer.build_scene(server, run)
    server.stop()


@pytest.fixture()
def fit_dir(tmp_path):
    from gpjax_isp.io.contacts import save_contacts

    write_belief(tmp_path / "belief.ply", (3.0, 6.0))
    (tmp_path / "summary.json").write_text(json.dumps({"contacts": 3}))
    save_contacts(tmp_path / "contacts.csv", *contact_data())
    return tmp_path


def glb_colors(handle) -> np.ndarray:
    import trimesh

    mesh = trimesh.load(io.BytesIO(handle.glb_data), file_type="glb", force="mesh", process=False)
    return np.asarray(mesh.visual.vertex_colors)[:, :3]


def test_load_run_reads_the_explore_folder(explore_dir):
    run = viewer.load_run(explore_dir[0])
    assert run.kind == "explore" and [g.grasp for g in run.grasps] == [1, 2]
    np.testing.assert_allclose(run.std_range_mm, [1.0, 20.0], rtol=1e-6)
    first, second = run.grasps
    assert first.planned.shape == (PLANNED_STEPS, 14) and first.executed.shape == (EXECUTED_STEPS, 14)
    assert len(first.contacts) == 0 and len(second.contacts) == 3 and second.new_contacts == 3
    np.testing.assert_allclose(np.linalg.norm(second.normals, axis=1), 1.0, rtol=1e-6)
    assert first.metrics["eps"] == "0.8"


def test_each_grasp_has_a_belief_mesh_coloured_on_the_legend_scale(explore_scene):
    from matplotlib import colormaps

    run, handles = explore_scene
    beliefs = {g.grasp: handles[f"/grasp_{g.grasp:02d}/belief"] for g in run.grasps}
    assert sorted(k for k in handles if k.endswith("/belief")) == ["/grasp_01/belief", "/grasp_02/belief"]
    colors = {g: glb_colors(h) for g, h in beliefs.items()}
    ends = np.round(255 * colormaps[viewer.COLORMAP]([0.0, 1.0])[:, :3]).astype(np.uint8)
    std = {g.grasp: g.std_mm for g in run.grasps}
    np.testing.assert_array_equal(colors[1][np.argmin(std[1])], ends[0])    # 1 mm, the legend's min
    np.testing.assert_array_equal(colors[1][np.argmax(std[1])], ends[1])    # 20 mm, its max
    assert not np.any(np.all(colors[2] == ends[1], axis=1))                 # grasp 2 stays below 20 mm
    legend = handles["gui/legend"].content
    assert "1.00 mm" in legend and "20.00 mm" in legend and viewer.COLORMAP in legend


def test_robot_postures_draw_every_robot_geom(explore_dir, explore_scene):
    _, robot_geoms = explore_dir
    _, handles = explore_scene
    for part in ("planned", "executed"):
        meshes = [k for k in handles if k.startswith(f"/grasp_01/{part}/")]
        assert len(meshes) == robot_geoms
    planned = handles["/grasp_01/planned/hand_f1_dist"].vertices
    executed = handles["/grasp_01/executed/hand_f1_dist"].vertices
    assert np.abs(planned - executed).max() > 0.01   # the executed fingers flexed 0.4 rad
    assert "/object/object_0" in handles and "/environment/table" in handles


def test_fingertip_paths_and_contact_normals(explore_scene):
    _, handles = explore_scene
    tips = handles["/grasp_01/tips"].points
    assert tips.shape == (3 * (EXECUTED_STEPS - 1), 2, 3)
    np.testing.assert_allclose(tips[1:EXECUTED_STEPS - 1, 0], tips[:EXECUTED_STEPS - 2, 1], atol=1e-6)
    assert "/grasp_01/contacts" not in handles
    assert len(handles["/grasp_02/contacts"].points) == 3
    normals = handles["/grasp_02/normals"].points
    np.testing.assert_allclose(np.linalg.norm(normals[:, 1] - normals[:, 0], axis=1), viewer.NORMAL_LENGTH,
                               rtol=1e-3)


def test_slider_shows_one_grasp_and_checkboxes_hide_robots(explore_scene):
    run, handles = explore_scene
    slider = handles["gui/grasp"]
    assert slider.max - slider.min + 1 == len(run.grasps)
    frames = [handles["/grasp_01"], handles["/grasp_02"]]
    assert [f.visible for f in frames] == [False, True]
    slider.value = 0
    assert [f.visible for f in frames] == [True, False] and "grasp 01" in handles["gui/info"].content
    slider.value = 1
    assert [f.visible for f in frames] == [False, True]
    handles["gui/planned"].value = False
    assert not handles["/grasp_01/planned"].visible and handles["/grasp_01/executed"].visible
    handles["gui/planned"].value = True
    assert handles["/grasp_01/planned"].visible


def test_fit_folder_shows_its_belief_and_contacts(fit_dir):
    viser = pytest.importorskip("viser")
    server = viser.ViserServer(port=0, verbose=False)
    try:
        run = viewer.load_run(fit_dir)
        handles = viewer.build_scene(server, run)
    finally:
        server.stop()
    assert run.kind == "fit" and len(run.grasps) == 1
    assert {"/fit/belief", "/fit/contacts", "/fit/normals"} <= set(handles) and "gui/grasp" not in handles
    assert "3.00 mm" in handles["gui/legend"].content and "6.00 mm" in handles["gui/legend"].content


def test_robot_geometry_poses_the_model(explore_dir):
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(explore_dir[0] / "scene.xml"))
    geoms = viewer.robot_geometry(model, model.qpos0)
    assert len(geoms) == explore_dir[1]
    for geom in geoms:
        assert geom.vertices.shape[1] == 3 and geom.faces.max() < len(geom.vertices) and geom.rgba.shape == (4,)
    with pytest.raises(ValueError, match="qpos"):
        viewer.robot_geometry(model, np.zeros(3))


def test_load_run_names_a_folder_that_is_no_output(tmp_path):
    with pytest.raises(ValueError, match=re.escape(str(tmp_path))):
        viewer.load_run(tmp_path)
    with pytest.raises(ValueError, match="does not exist"):
        viewer.load_run(tmp_path / "missing")
    write_belief(tmp_path / "belief_01.ply", (1.0, 2.0))
    with pytest.raises(ValueError, match="scene.xml"):
        viewer.load_run(tmp_path)


def test_view_of_a_missing_folder_exits_2_with_one_line(tmp_path, capsys):
    assert cli.main(["view", str(tmp_path / "missing")]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("gpisp view: error:") and "missing" in err


def test_without_viser_the_module_imports_and_view_says_how_to_install(fit_dir):
    code = textwrap.dedent(f"""
        import sys
        sys.modules['viser'] = None   # import viser fails
        from gpjax_isp.optimisation import cli, viewer
        assert not any(m.split('.')[0] in ('mujoco', 'viser') for m in sys.modules if sys.modules[m])
        sys.exit(cli.main(['view', {str(fit_dir)!r}]))
    """)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 2, out.stderr
    assert "pip install 'gpjax-isp[view]'" in out.stderr and out.stderr.count("\n") == 1


def chromium_screenshot(url: str, path) -> None:
    """Opens url in headless Chromium (Playwright, else Selenium) and saves a PNG; skips
    the test when no browser or driver is installed."""
    browser = next((shutil.which(b) for b in ("chromium", "chromium-browser", "google-chrome") if shutil.which(b)),
                   None)
    flags = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--window-size=1280,800"]
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    if sync_playwright is not None:
        with sync_playwright() as p:
            page = p.chromium.launch(executable_path=browser, args=flags).new_page(
                viewport={"width": 1280, "height": 800})
            page.goto(url)
            page.wait_for_selector("canvas", timeout=60_000)
            time.sleep(8.0)
            page.screenshot(path=str(path))
        return
    try:
        from selenium import webdriver
        from selenium.webdriver.common.by import By
        from selenium.webdriver.support.ui import WebDriverWait
    except ImportError:
        pytest.skip("no browser driver: pip install playwright or selenium (and chromium)")
    driver_path = shutil.which("chromedriver")
    if browser is None or driver_path is None:
        pytest.skip("selenium needs chromium and chromedriver on PATH (e.g. apt-get install chromium chromium-driver)")
    options = webdriver.ChromeOptions()
    options.binary_location = browser
    for flag in ["--headless=new", *flags]:
        options.add_argument(flag)
    driver = webdriver.Chrome(options=options, service=webdriver.ChromeService(executable_path=driver_path))
    try:
        driver.get(url)
        WebDriverWait(driver, 60).until(lambda d: d.find_elements(By.TAG_NAME, "canvas"))
        time.sleep(8.0)
        driver.save_screenshot(str(path))
    finally:
        driver.quit()


@pytest.mark.slow
def test_page_renders_in_headless_chromium(explore_dir, tmp_path):
    viser = pytest.importorskip("viser")
    from PIL import Image

    server = viser.ViserServer(port=0, verbose=False)
    try:
        viewer.build_scene(server, viewer.load_run(explore_dir[0]))
        shot = tmp_path / "viewer.png"
        chromium_screenshot(f"http://localhost:{server.get_port()}", shot)
    finally:
        server.stop()
    if os.environ.get("GPISP_VIEWER_SCREENSHOT"):
        shutil.copy(shot, os.environ["GPISP_VIEWER_SCREENSHOT"])
    pixels = np.asarray(Image.open(shot).convert("RGB"), float)
    assert pixels.std() > 10.0 and len(np.unique(pixels.reshape(-1, 3), axis=0)) > 50
