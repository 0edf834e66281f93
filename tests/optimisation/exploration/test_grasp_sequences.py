"""Explorative grasp sequences end to end: the short version of ``gpisp explore``."""

import csv
import json

import numpy as np
import pytest

from gpjax_isp.optimisation import cli


def test_gpisp_explore_short_run_writes_the_report(tmp_path):
    out = tmp_path / "report"
    rc = cli.main(["explore", "--out", str(out), "--grasps", "2", "--directions", "2", "--horizon", "8",
                   "--resolution", "16", "--seed", "3", "--refit-every", "2"])
    assert rc == 0
    rows = list(csv.DictReader((out / "metrics.csv").open()))
    assert [int(r["grasp"]) for r in rows] == [0, 1, 2]
    # the hand-set 3 cm is the start; after grasp 2 the width is re-estimated (if enough contacts)
    widths = [float(r["width"]) for r in rows]
    assert widths[0] == widths[1] == pytest.approx(0.03)
    assert np.isfinite(widths[2]) and 0.0 < widths[2] < 1.0
    assert int(rows[-1]["total_contacts"]) >= 1
    # every finger's contact: a grasp that touched reports how many fingers did
    assert all(int(r["fingers"]) <= int(r["contacts"]) for r in rows[1:])
    # the aware choice keeps the grasp: its candidate within 2x of the lowest cost
    for r in rows[1:]:
        assert float(r["candidate_cost"]) <= 2 * float(r["lowest_candidate_cost"]) + 1e-12
        assert float(r["score"]) >= float(r["lowest_cost_score"])
    for r in rows:
        assert np.isfinite(float(r["eps"])) and float(r["omega"]) > 0
    # contacts make the belief more certain on the true surface
    assert float(rows[-1]["omega"]) <= float(rows[0]["omega"]) * 1.05
    summary = json.loads((out / "summary.json").read_text())
    assert summary["grasps"] == 2 and summary["controller"] == "aware"
    assert summary["plan_status_codes"] == {"0": "OK", "1": "NO_GRASP", "2": "FAILED", "3": "COLLISION"}
    assert sum(summary["plan_statuses"].values()) == 2  # one status per grasp, by name
    for name in ("metrics.png", "belief_00.png", "belief_01.png", "belief_02.png", "belief_02.ply",
                 "belief_02.npz", "run.json", "scene.xml"):
        assert (out / name).stat().st_size > 0, name
    if summary["pictures_skipped"] is None:  # MuJoCo's pictures: one per grasp, the animation of both paths
        import imageio.v3 as iio

        for name in ("grasp_01.png", "grasp_02.png"):
            image = iio.imread(out / name)
            assert image.shape == (480, 640, 3) and image.std() > 5, name
        frames = iio.imread(out / "exploration.gif", index=None)
        assert 4 <= len(frames) <= 18 and frames.shape[1:3] == (300, 400)
    else:  # no OpenGL here: the reason is on record and no picture was written
        assert "OpenGL" in summary["pictures_skipped"]
        assert not list(out.glob("grasp_*.png")) and not (out / "exploration.gif").exists()
    import mujoco

    scene = mujoco.MjModel.from_xml_path(str(out / "scene.xml"))  # MuJoCo loads it on its own
    assert mujoco.mj_name2id(scene, mujoco.mjtObj.mjOBJ_BODY, "object") >= 0
    keys = [mujoco.mj_id2name(scene, mujoco.mjtObj.mjOBJ_KEY, i) for i in range(scene.nkey)]
    assert keys == ["home", "grasp_01", "grasp_02"]
    with np.load(out / "trajectories.npz") as f:
        paths = {k: f[k] for k in f.files}
    assert sorted(paths) == ["executed_01", "executed_02", "planned_01", "planned_02"]
    assert paths["planned_01"].shape == (9, 14) and paths["executed_02"].shape[1] == 14
    d = mujoco.MjData(scene)
    mujoco.mj_resetDataKeyframe(scene, d, 2)  # the keyframe is the executed path's end
    from gpjax_isp.robot.model import load_robot

    np.testing.assert_allclose(d.qpos, load_robot().coupling @ paths["executed_02"][-1], atol=1e-5)  # MJCF: 6 digits
    # the same folder again: refused without --resume (it truncated metrics.csv)
    assert cli.main(["explore", "--out", str(out), "--grasps", "2"]) == 2
    # resume: the run killed after grasp 1 (its grasp-2 files gone, a torn row) and resumed
    # ends with the same records as the uninterrupted run (same compiled planner)
    import shutil

    flags = ["--grasps", "2", "--directions", "2", "--horizon", "8", "--resolution", "16", "--seed", "3",
             "--refit-every", "2"]
    killed = tmp_path / "killed"
    shutil.copytree(out, killed)
    for name in ("belief_02.npz", "belief_02.ply", "belief_02.png"):
        (killed / name).unlink()
    lines = (out / "metrics.csv").read_text().splitlines()
    (killed / "metrics.csv").write_text("\n".join(lines[:3]) + "\n" + lines[3][:25])
    assert cli.main(["explore", "--out", str(killed), "--resume", *flags]) == 0
    a, b = (list(csv.DictReader((d / "metrics.csv").open())) for d in (out, killed))
    assert [r["grasp"] for r in b] == ["0", "1", "2"]
    for ra, rb in zip(a, b):
        ra.pop("planning_time"), rb.pop("planning_time")
        assert ra == rb
    with np.load(killed / "trajectories.npz") as f:  # the resumed run's paths and keyframes
        assert sorted(f.files) == sorted(paths)
        np.testing.assert_allclose(f["executed_02"], paths["executed_02"])
    resumed = mujoco.MjModel.from_xml_path(str(killed / "scene.xml"))
    assert [mujoco.mj_id2name(resumed, mujoco.mjtObj.mjOBJ_KEY, i) for i in range(resumed.nkey)] == keys
    assert cli.main(["explore", "--out", str(out), "--resume", *flags[:-4], "--seed", "4"]) == 2  # other run
    assert cli.main(["explore", "--out", str(tmp_path / "none"), "--resume"]) == 2


def test_config_checks_and_its_own_belief_defaults():
    from gpjax_isp.optimisation.exploration.belief import BeliefConfig
    from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig

    from gpjax_isp.optimisation.exploration.grasp_sequences import CONTROLLERS

    from gpjax_isp.robot.environment import ALL_KINDS

    assert cli.EXPLORE_CONTROLLERS == CONTROLLERS and cli.EXPLORE_OBJECTS == ALL_KINDS
    cfg = ExploreConfig(grasps=3, max_contacts=4)
    assert cfg.capacity == 16 and cfg.all_fingers            # 1 + 3 x 4 + 3 fantasy rows
    assert [ExploreConfig(controller=c).planner_config().selection for c in CONTROLLERS] == [
        "cost", "variance", "information"]
    weighted = ExploreConfig(aware_objective="weighted")
    assert weighted.weighted_variance and weighted.planner_config().selection == "cost"
    assert not ExploreConfig(controller="naive", aware_objective="weighted").weighted_variance
    assert (cfg.belief.width, cfg.belief.bias) == (0.03, 0.04)  # the fingertip explorer's differ
    assert cfg.belief.free_space and cfg.measure_cells == 32
    for kwargs, name in (({"controller": "greedy"}, "controller"), ({"grasps": 0}, "grasps"),
                         ({"max_contacts": 0}, "max_contacts"), ({"measure_cells": 1.5}, "measure_cells"),
                         ({"aware_objective": "sum"}, "aware_objective"), ({"all_fingers": 1}, "all_fingers")):
        with pytest.raises(ValueError, match=name):
            ExploreConfig(**kwargs)
    with pytest.raises(TypeError, match="belief"):
        ExploreConfig(belief={"width": 0.03})
    with pytest.raises(ValueError, match="free_noise_variance"):
        ExploreConfig(belief=BeliefConfig(free_noise_variance=0.0))


def test_batched_measures_equal_the_per_environment_measures():
    import numpy as np

    from gpjax_isp.robot.model import load_robot
    from gpjax_isp.robot.environment import sample_environment, sample_object_surface
    from gpjax_isp.optimisation.exploration.grasp_sequences import (ExploreConfig, _BatchMeasures, _stack, belief_measures, initial_belief,
                                          measure_grid)

    robot = load_robot()
    cfg = ExploreConfig(grasps=2, measure_cells=20, surface_samples=100)
    envs = [sample_environment(s, k, robot=robot) for s, k in ((0, "small"), (1, "lengthy"), (2, "big"))]
    truth = [sample_object_surface(e, cfg.surface_samples, 10 + i, robot=robot)[0] for i, e in enumerate(envs)]
    rng = np.random.default_rng(0)
    models = []
    for e in envs:
        m = initial_belief(e, cfg)
        pts = np.asarray(e.contact_point) + 0.02 * rng.normal(size=(4, 3))
        models.append(m.add(pts, np.tile(np.asarray(e.contact_normal), (4, 1))))
    batch = _BatchMeasures(envs, truth, cfg, robot)
    got = batch(_stack(models))
    want = np.array([belief_measures(m, e, measure_grid(e, cfg), t) for m, e, t in zip(models, envs, truth)])
    np.testing.assert_allclose(got[:, :3], want, rtol=1e-9, atol=1e-12)
    # Chamfer and F-score: the visible part of each belief's level set against the object
    from gpjax_isp.geometry import measures
    from gpjax_isp.robot.environment import HIDDEN

    for i, (m, e) in enumerate(zip(models, envs)):
        grid = measure_grid(e, cfg)
        surface = measures.level_set(np.asarray(measures.mean_on_grid(m, grid.axes())).reshape(-1), grid)
        visible = surface.points[:, 2] >= float(e.position[2]) + HIDDEN
        assert np.all(batch.visible(surface, float(e.position[2])).points[:, 2] >= e.position[2] + HIDDEN)
        ref = measures.surface_agreement(measures.Surface(surface.points[visible], surface.weights[visible]),
                                         batch.truth_dense[i], 0.005)
        np.testing.assert_allclose(got[i, 3:], [ref.chamfer, ref.f_score], rtol=1e-12)
        assert 0.0 <= got[i, 4] <= 1.0


@pytest.mark.slow
def test_planned_grasps_capture_the_t_shape_concavity():
    """Thesis fig. 7.5: after a few planned explorative grasps the belief is a T, with the
    concave corners between bar and stem outside and the capsule axes inside. The figure's
    explore-grasp is the thesis' weighted variance task (6.2), not the default constrained
    choice: with that one six grasps left 0.56 of the axis points inside. From four initial
    contacts (seeds 0-3) in one batch, the claim holds for their median, because a single
    sequence is chaotic: the planner carries rounding into later grasps. Twelve grasps, as
    in ``benchmarks/t_shape_grasps.py``. After eight, the median was at least 0.8 without
    the planner's via point and 0.72 with it (0.72 / 0.72 / 0.72 / 0.89), probably because
    paths that no longer sweep through the object no longer touch the stem on the way."""
    from gpjax_isp.robot.objects import axis_points, t_shape_corners, t_shape_primitives, to_world
    from gpjax_isp.robot.environment import make_environment
    from gpjax_isp.optimisation.exploration.belief import BeliefConfig
    from gpjax_isp.optimisation.exploration.grasp_sequences import ExploreConfig, explore_sequences
    from gpjax_isp.optimisation.planning.planner import PlannerConfig

    seeds = [0, 1, 2, 3]
    envs = [make_environment(t_shape_primitives(tube=0.02), (0.58, 0.0), 0.3, contact_seed=s, seed=s) for s in seeds]
    cfg = ExploreConfig(grasps=12, controller="aware", belief=BeliefConfig(width=0.04, bias=0.04),
                        planner=PlannerConfig(n_directions=8, horizon=16), aware_objective="weighted")
    res = explore_sequences(envs, cfg, seeds=seeds)
    first, last, corners, inside = [], [], [], []
    for k, (env, model) in enumerate(zip(envs, res.models)):
        records = [r for r in res.records if r.run == k]
        first.append(records[0].eps)
        last.append(records[-1].eps)
        corners.append(bool(np.all(np.asarray(model.mean(to_world(t_shape_corners(0.02), env))) > 0)))
        inside.append(float(np.mean(np.asarray(model.mean(axis_points(env.primitives, env))) < 0)))
    summary = dict(first=first, last=last, corners=corners, inside=inside)
    assert np.median(last) < 0.8 < np.min(first), summary
    assert all(corners), summary
    assert np.median(inside) >= 0.8, summary


def test_free_space_points_correct_the_belief_only_where_it_contradicts_the_miss():
    """After a grasp that touched nothing, the fingertip caps' centres were at least the
    cap radius r from the object: those the belief puts nearer (m < r) become values m = r."""
    import jax.numpy as jnp

    from gpjax_isp import GPISP
    from gpjax_isp.robot.model import fingertip_centres, fingertip_geometry, load_robot
    from gpjax_isp.optimisation.exploration.grasp_sequences import free_space_points

    robot = load_robot()
    qs = np.stack([robot.q_home, robot.q_home + 0.03])
    caps = fingertip_centres(robot, qs).reshape(-1, 3)
    r = fingertip_geometry(robot, 1).radius
    u = np.random.default_rng(0).normal(size=(40, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    centre = caps.mean(0)
    wrong = GPISP.fit(centre + 0.08 * u, u, width=0.04, bias=0.04, capacity=48)  # swallows the hand
    m = np.asarray(wrong.mean(jnp.asarray(caps)))
    assert np.all(m < r)
    pts, vals = free_space_points(robot, wrong, qs, limit=4)
    assert pts.shape == (4, 3) and np.all(vals == r)
    np.testing.assert_allclose(pts, caps[np.argsort(m)[:4]])
    corrected = wrong.add(pts, None, values=vals, point_noise=2.5e-5)
    assert np.all(np.asarray(corrected.mean(jnp.asarray(pts))) > m[np.argsort(m)[:4]] + 0.5 * r)
    far = GPISP.fit(centre[None] + np.array([[0.0, 0.0, -0.5]]), np.array([[0.0, 0.0, 1.0]]), width=0.04,
                    bias=0.04)
    pts, vals = free_space_points(robot, far, qs, limit=6)
    assert pts.shape == (0, 3) and vals.shape == (0,)


def test_select_contacts_keeps_one_of_coincident_contacts_and_spreads_over_geoms():
    """MuJoCo reports a touch of a box edge as several coincident contacts: the belief
    gets it once; the kept contacts cover distinct robot geoms first."""
    from types import SimpleNamespace

    from gpjax_isp.optimisation.exploration.grasp_sequences import CONTACT_MERGE_DISTANCE, select_contacts

    up, side = [0.0, 0.0, 1.0], [0.0, 1.0, 0.0]
    pts = np.array([[0.5, 0.0, 0.14], [0.5, 0.0, 0.14 + 0.2 * CONTACT_MERGE_DISTANCE], [0.45, 0.0, 0.14],
                    [0.44, 0.0, 0.14], [0.5, 0.02, 0.10]])
    result = SimpleNamespace(points=pts, normals=np.array([up, up, up, up, side]), geoms=np.array([7, 7, 7, 8, 9]))
    p, n = select_contacts(result, 6)
    np.testing.assert_array_equal(p, pts[[0, 3, 4, 2]])
    np.testing.assert_array_equal(n[-1], up)
    p, n = select_contacts(result, 2)
    np.testing.assert_array_equal(p, pts[[0, 3]])
    empty = SimpleNamespace(points=np.zeros((0, 3)), normals=np.zeros((0, 3)), geoms=np.zeros(0, int))
    p, n = select_contacts(empty, 3)
    assert p.shape == (0, 3) and n.shape == (0, 3)


def test_a_grasp_that_taught_nothing_is_not_repeated_on_the_same_belief():
    """An uninformative grasp (no contact, no free-space value) leaves the belief as it
    was; its candidate is excluded from the next plan, and all are allowed again once
    every one was tried or the belief changed. A resumed run rebuilds the same mask from
    the records."""
    from gpjax_isp.optimisation.exploration.grasp_sequences import excluded_after, excluded_from_records

    assert excluded_after(frozenset(), 3, 0, 8) == {3}
    assert excluded_after(frozenset({3}), 5, 0, 8) == {3, 5}
    assert excluded_after(frozenset({3, 5}), 1, 2, 8) == frozenset()          # the belief changed
    assert excluded_after(frozenset({0}), 1, 0, 2) == frozenset()             # all K tried
    assert excluded_after(frozenset({3}), -1, 0, 8) == frozenset()            # no known candidate
    records = [{"contacts": 0, "free_points": 0, "candidate_index": 2},
               {"contacts": 0, "free_points": 0, "candidate_index": 4},
               {"contacts": 1, "free_points": 0, "candidate_index": 1},
               {"contacts": 0, "free_points": 0, "candidate_index": 6}]
    assert excluded_from_records(records[:2], 8) == {2, 4}
    assert excluded_from_records(records, 8) == {6}
    assert excluded_from_records([{"contacts": 0, "free_points": 0}], 8) == frozenset()  # older records


def test_the_explorer_plans_another_candidate_after_a_grasp_that_taught_nothing(monkeypatch):
    """The planner of the short ``gpisp explore`` run (K = 2), with every grasp played as
    stopped by a self-collision before any contact: grasp 2 takes the other candidate."""
    from gpjax_isp.optimisation.exploration import grasp_sequences as G
    from gpjax_isp.optimisation.planning.planner import PlannerConfig
    from gpjax_isp.robot.environment import sample_environment

    def stopped(robot, world, model, trajectory, config):
        return G._Played(model, 0, 0, 0, "self", np.asarray(trajectory)[:1])

    monkeypatch.setattr(G, "_play_grasp", stopped)
    cfg = G.ExploreConfig(grasps=2, planner=PlannerConfig(n_directions=2, horizon=8), measure_cells=16)
    res = G.explore_sequences([sample_environment(3, "small")], cfg)
    picked = [r.candidate_index for r in res.records]
    assert picked[0] == -1 and {picked[1], picked[2]} == {0, 1}, picked
    assert [r.reason for r in res.records[1:]] == ["self", "self"]
    rows = [r._asdict() for r in res.records[1:]]
    assert G.excluded_from_records(rows[:1], 2) == {picked[1]}
