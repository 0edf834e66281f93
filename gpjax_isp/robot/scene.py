"""Scenes for MuJoCo C: the robot and its table plus one object, built with MjSpec.

A scene is for checks in the simulator (contacts, signed distances, a physics roll-out
with the position actuators), not for the kinematics, which use the robot alone.
The object is a list of primitives (sphere, capsule, cylinder, box) or a triangle mesh
(e.g. from trimesh), placed at a pose in the world; its geoms are named ``object_<k>``
and it may get a free joint. MuJoCo collides a mesh through its convex hull: build a
non-convex object from several primitives or convex pieces.

Notation:
    nq = 15  robot qpos (see :mod:`gpjax_isp.robot.model`); the scene's qpos is the robot's
             followed by the object's free joint (7: position, quaternion w-first), if any.
    n = 14   robot configuration q.
    G        geoms.

Sizes follow MuJoCo: sphere (r,), capsule and cylinder (r, half_length) along the local
z-axis, box (half_x, half_y, half_z); quaternions are (w, x, y, z).

Example:
    >>> robot = load_robot()
    >>> scene = build_scene([Primitive("cylinder", (0.04, 0.08), pos=(0, 0, 0.08))],
    ...                     pos=(0.6, 0.1, 0.0), robot=robot)
    >>> data = mujoco.MjData(scene.model)
    >>> data.qpos[:] = scene.qpos(robot.q_home)
    >>> mujoco.mj_forward(scene.model, data)
"""

from __future__ import annotations

import copy
from typing import NamedTuple, Sequence

import jax.numpy as jnp
import mujoco
import numpy as np

from gpjax_isp.geometry.decomposition import convex_parts
from gpjax_isp.geometry.grid import infer_bounds
from gpjax_isp.geometry.meshing import NoSurfaceError, marching_cubes
from gpjax_isp.potentials import OptimisticPotential
from gpjax_isp.robot.model import GROUPS, TABLE_GEOM, Robot, load_robot, quat_matrix

__all__ = ["BLOCK_SIZE", "MeshShape", "Primitive", "Scene", "belief_scene", "build_scene", "OBJECT_PREFIX",
           "with_friction"]

OBJECT_PREFIX = "object"
OBJECT_GROUP = 0  # shown by default renderers, like the table
BLOCK_SIZE = 0.02  # m, the convex parts of a belief scene: a concavity wider than this stays open
_TYPES = {
    "sphere": (mujoco.mjtGeom.mjGEOM_SPHERE, 1),
    "capsule": (mujoco.mjtGeom.mjGEOM_CAPSULE, 2),
    "cylinder": (mujoco.mjtGeom.mjGEOM_CYLINDER, 2),
    "box": (mujoco.mjtGeom.mjGEOM_BOX, 3),
}


class Primitive(NamedTuple):
    """One primitive of an object, posed in the object frame.

    Attributes:
        type: 'sphere', 'capsule', 'cylinder' or 'box'.
        size: MuJoCo size, see the module docstring.
        pos: (3,) position in the object frame.
        quat: (4,) orientation (w, x, y, z) in the object frame.
    """
    type: str
    size: Sequence[float]
    pos: Sequence[float] = (0.0, 0.0, 0.0)
    quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0)


class MeshShape(NamedTuple):
    """A triangle mesh in the object frame (a ``trimesh.Trimesh`` works as well).

    Attributes:
        vertices: (V, 3) vertex positions.
        faces: (F, 3) vertex indices, counter-clockwise seen from outside.
    """
    vertices: np.ndarray
    faces: np.ndarray


class Scene(NamedTuple):
    """A compiled scene and the ids a contact check needs.

    Attributes:
        model: the MuJoCo model.
        robot: the robot it was built from.
        arm_geom_ids: (Ga,) ids of the arm collision geoms.
        hand_geom_ids: (Gh,) ids of the hand collision geoms.
        object_geom_ids: (Go,) ids of the object geoms.
        table_geom_id: id of the table geom.
        object_body_id: id of the object body.
        robot_qpos_adr: (nq,) qpos addresses of the robot joints, in robot qpos order.
        object_qpos_adr: address of the object's free joint (7 entries), or -1.
        spec: the MjSpec the model was compiled from (for :meth:`to_xml`), or None.
    """
    model: mujoco.MjModel
    robot: Robot
    arm_geom_ids: np.ndarray
    hand_geom_ids: np.ndarray
    object_geom_ids: np.ndarray
    table_geom_id: int
    object_body_id: int
    robot_qpos_adr: np.ndarray
    object_qpos_adr: int
    spec: mujoco.MjSpec | None = None

    def to_xml(self) -> str:
        """The scene (robot, table, object) as MJCF text that MuJoCo loads on its own, e.g.
        ``python -m mujoco.viewer --mjcf scene.xml``.

        Raises:
            ValueError: for a scene built without its MjSpec.
        """
        if self.spec is None:
            raise ValueError("this scene keeps no MjSpec (build it with build_scene)")
        return self.spec.to_xml()

    @property
    def robot_geom_ids(self) -> np.ndarray:
        """(Ga + Gh,) ids of all robot collision geoms."""
        return np.concatenate([self.arm_geom_ids, self.hand_geom_ids])

    def qpos(self, q, object_pose: Sequence[float] | None = None) -> np.ndarray:
        """Full scene qpos for a robot configuration.

        Args:
            q: (n,) robot configuration.
            object_pose: (7,) position and quaternion of a free object; None keeps the
                pose the scene was built with.

        Returns:
            (model.nq,) qpos.
        """
        qpos = self.model.qpos0.copy()
        qpos[self.robot_qpos_adr] = self.robot.coupling @ self.robot.check_q(q)
        if object_pose is not None:
            if self.object_qpos_adr < 0:
                raise ValueError("the object has no free joint")
            qpos[self.object_qpos_adr:self.object_qpos_adr + 7] = object_pose
        return qpos


def build_scene(shape: Primitive | Sequence[Primitive] | MeshShape | object,
                pos: Sequence[float],
                quat: Sequence[float] = (1.0, 0.0, 0.0, 0.0), *,
                robot: Robot | None = None,
                free_joint: bool = False,
                density: float = 500.0,
                table_tolerance: float = 1e-3,
                rgba: Sequence[float] = (0.6, 0.6, 0.65, 1.0)) -> Scene:
    """Robot, table and one object at a pose, compiled to a MuJoCo model.

    The object must lie in the workspace: no point below the table top by more than
    ``table_tolerance``, and some point within ``robot.reach`` of the shoulder.

    Args:
        shape: a Primitive, a sequence of them, a MeshShape or anything with
            ``vertices`` (V, 3) and ``faces`` (F, 3) (a trimesh.Trimesh), or a sequence
            of meshes (convex parts, each collided as its own hull).
        pos: (3,) object frame position in the world.
        quat: (4,) object frame orientation (w, x, y, z).
        robot: the robot; defaults to :func:`gpjax_isp.robot.model.load_robot`.
        free_joint: give the object a free joint (for physics); else it is fixed.
        density: kg / m^3 for the object's inertia.
        table_tolerance: allowed depth (m) of the object below the table top.
        rgba: object colour.

    Returns:
        The Scene.

    Raises:
        ValueError: for an unknown primitive type, a bad size or mesh, or an object
            outside the workspace.
    """
    robot = load_robot() if robot is None else robot
    pos, quat, rot = _object_pose(pos, quat)
    parts, lowest, nearest = _object_parts(shape, rot, pos, robot.shoulder)
    _check_workspace(robot, lowest, nearest, table_tolerance)
    spec = mujoco.MjSpec.from_file(robot.xml_path)
    _add_object(spec, parts, pos, quat, free_joint=free_joint, density=density, rgba=rgba)
    return _scene_of(spec.compile(), robot)._replace(spec=spec)


def belief_scene(belief, *, robot: Robot | None = None, resolution: int = 40,
                 table_clearance: float = 1e-3, free_joint: bool = True, density: float = 500.0,
                 level_std: float = 0.0, block_size: float | None = BLOCK_SIZE) -> Scene:
    """A scene whose object is a belief's solid above the table, to simulate grasps on
    the belief (e.g. :mod:`gpjax_isp.optimisation.planning.verify`).

    The grid is the box of the belief's observations padded by the grid's default (in
    widths), cut ``table_clearance`` above the table top (z = 0): the part of a belief
    below the table is no object. MuJoCo collides a mesh through its convex hull, so the
    solid is cut into convex parts of ``block_size`` metres
    (:func:`~gpjax_isp.geometry.decomposition.convex_parts`): a belief of a non-convex
    object (an L, a cup's cavity, two separate bodies) keeps the concavities wider than a
    block. ``block_size=None`` meshes the zero surface by marching cubes
    (:func:`~gpjax_isp.geometry.meshing.marching_cubes`) into one mesh, which simulates
    as its hull.

    Args:
        belief: a 3-D GPISP in world coordinates (anything ``marching_cubes`` meshes
            with bounds inferred from its observations).
        robot: the robot; defaults to :func:`gpjax_isp.robot.model.load_robot`.
        resolution: grid nodes per axis (>= 2).
        table_clearance: metres between the table top and the mesh's lowest cut (> 0).
        free_joint, density: as :func:`build_scene`.
        level_std: c, standard deviations: the zero set of m(x) + c sigma(x)
            (:class:`~gpjax_isp.potentials.OptimisticPotential` with beta = -c) instead
            of the mean's; c > 0 shrinks the object where the belief is unsure (a
            pessimistic belief), c < 0 grows it. 0 (default): the mean's surface.
        block_size: the convex parts' edge (m, > 0), or None for one hull.

    Returns:
        The Scene (object pose at the world origin, the mesh in world coordinates).

    Raises:
        ValueError: for a bad ``table_clearance`` or ``block_size``, or when the belief has no observations
            or no zero surface above the table
            (:class:`~gpjax_isp.geometry.meshing.NoSurfaceError`).
    """
    if not (np.isfinite(table_clearance) and table_clearance > 0):
        raise ValueError(f"table_clearance must be a positive number of metres, got {table_clearance!r}")
    if isinstance(level_std, bool) or not isinstance(level_std, (int, float)) or not np.isfinite(level_std):
        raise ValueError(f"level_std must be a finite number of standard deviations, got {level_std!r}")
    bounds = infer_bounds(belief)
    if bounds.shape != (2, 3):
        raise ValueError(f"belief_scene needs a 3-D belief, got bounds of shape {bounds.shape}")
    bounds[0, 2] = max(bounds[0, 2], table_clearance)
    if bounds[1, 2] <= bounds[0, 2]:
        raise ValueError("the belief's observations all lie below the table top")
    surface = belief if level_std == 0 else OptimisticPotential(belief, jnp.asarray(-level_std, belief.dtype))
    if block_size is None:
        mesh = marching_cubes(surface, bounds, resolution, with_variance=False)
        shape = MeshShape(mesh.vertices, mesh.faces)
    else:
        shape = [MeshShape(p.vertices, p.faces) for p in convex_parts(surface, bounds, resolution,
                                                                        block_size=block_size)]
        if not shape:
            raise NoSurfaceError("grid")
    return build_scene(shape, (0.0, 0.0, 0.0), robot=robot, free_joint=free_joint, density=density)


def with_friction(scene: Scene, factor: float) -> Scene:
    """The scene with every geom's sliding friction times ``factor`` (> 0), on a copy
    of its model (``scene`` is unchanged). MuJoCo takes the larger of two geoms'
    coefficients at a contact, so scaling all of them scales every contact's. A grasp
    that still holds at, e.g., 0.6 times the friction does not depend on the exact
    coefficient, which neither a belief nor a robot knows.

    Raises:
        TypeError: if ``scene`` is not a Scene.
        ValueError: if ``factor`` is not a finite number > 0.
    """
    if not isinstance(scene, Scene):
        raise TypeError(f"scene must be a Scene, got {type(scene).__name__}")
    if isinstance(factor, bool) or not isinstance(factor, (int, float, np.floating)) or not (
            np.isfinite(factor) and factor > 0):
        raise ValueError(f"factor must be a finite number > 0, got {factor!r}")
    model = copy.copy(scene.model)
    model.geom_friction[:, 0] *= float(factor)
    return scene._replace(model=model)


def _object_pose(pos, quat) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(pos (3,), unit quat (4,), rotation (3, 3)) of the object frame, checked."""
    pos = _vector(pos, 3, "pos")
    quat = _vector(quat, 4, "quat")
    if not np.linalg.norm(quat) > 0:
        raise ValueError("quat must be non-zero")
    quat = quat / np.linalg.norm(quat)
    return pos, quat, quat_matrix(quat)


def _object_parts(shape, rot: np.ndarray, pos: np.ndarray, shoulder: np.ndarray):
    """The object as a list of checked MeshShapes or of Primitives, with its lowest world
    z and a lower bound on its distance to the shoulder."""
    if _is_mesh(shape):
        shape = [shape]
    parts = [shape] if isinstance(shape, Primitive) else list(shape)
    if not parts:
        raise ValueError("the object needs at least one primitive or mesh")
    if all(_is_mesh(p) for p in parts):
        meshes = [_checked_mesh(p, k) for k, p in enumerate(parts)]
        world = np.concatenate([m.vertices for m in meshes]) @ rot.T + pos
        return meshes, float(world[:, 2].min()), float(np.linalg.norm(world - shoulder, axis=1).min())
    if any(_is_mesh(p) for p in parts):
        raise ValueError("an object is primitives or meshes, not both")
    primitives = parts
    lows, nears = zip(*(_primitive_extent(p, rot, pos, shoulder) for p in primitives))
    return primitives, min(lows), min(nears)


def _is_mesh(shape) -> bool:
    return hasattr(shape, "vertices") and hasattr(shape, "faces")


def _checked_mesh(shape, k: int) -> MeshShape:
    mesh = MeshShape(np.asarray(shape.vertices, float), np.asarray(shape.faces, int))
    if mesh.vertices.ndim != 2 or mesh.vertices.shape[1] != 3 or len(mesh.vertices) < 4:
        raise ValueError(f"mesh {k}: vertices must have shape (V >= 4, 3)")
    if mesh.faces.ndim != 2 or mesh.faces.shape[1] != 3 or len(mesh.faces) < 4:
        raise ValueError(f"mesh {k}: faces must have shape (F >= 4, 3)")
    if mesh.faces.min() < 0 or mesh.faces.max() >= len(mesh.vertices):
        raise ValueError(f"mesh {k}: faces index vertices that do not exist")
    return mesh


def _check_workspace(robot: Robot, lowest: float, nearest: float, table_tolerance: float) -> None:
    top = robot.table.top
    if lowest < top - table_tolerance:
        raise ValueError(f"object reaches {top - lowest:.3f} m below the table top "
                         f"(z = {top:.3f}); it must stand on or above the table")
    if nearest > robot.reach:
        raise ValueError(f"object is {nearest:.3f} m from the shoulder, beyond the "
                         f"robot's reach of {robot.reach:.3f} m")


def _add_object(spec, parts, pos, quat, *, free_joint: bool, density: float, rgba) -> None:
    """Adds the object body (geoms ``object_<k>``, optionally a free joint) to the spec."""
    body = spec.worldbody.add_body(name=OBJECT_PREFIX, pos=pos.tolist(),
                                   quat=quat.tolist())
    if free_joint:
        body.add_freejoint(name=f"{OBJECT_PREFIX}_free")
    common = dict(density=density, rgba=list(rgba), group=OBJECT_GROUP,
                  contype=1, conaffinity=1)
    for k, p in enumerate(parts):
        if isinstance(p, MeshShape):
            name = f"{OBJECT_PREFIX}_mesh" + (f"_{k}" if k else "")
            spec.add_mesh(name=name, uservert=p.vertices.ravel().tolist(), userface=p.faces.ravel().tolist())
            body.add_geom(name=f"{OBJECT_PREFIX}_{k}", type=mujoco.mjtGeom.mjGEOM_MESH, meshname=name, **common)
            continue
        gtype, nsize = _TYPES[p.type]
        body.add_geom(name=f"{OBJECT_PREFIX}_{k}", type=gtype,
                      size=list(p.size) + [0.0] * (3 - nsize),
                      pos=list(p.pos), quat=list(p.quat), **common)


def _scene_of(model: mujoco.MjModel, robot: Robot) -> Scene:
    """The Scene of a compiled model: geom ids by group, the object's body and qpos."""
    names = [mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or ""
             for g in range(model.ngeom)]
    robot_body = model.geom_bodyid != 0
    by_group = {grp: np.asarray([g for g, nm in enumerate(names) if robot_body[g]
                                 and nm.startswith(grp + "_")], dtype=np.int32)
                for grp in GROUPS}
    obj_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, OBJECT_PREFIX)
    jadr = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, j)
            for j in robot.joint_names]
    free_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, f"{OBJECT_PREFIX}_free")
    return Scene(
        model=model, robot=robot,
        arm_geom_ids=by_group["arm"], hand_geom_ids=by_group["hand"],
        object_geom_ids=np.flatnonzero(model.geom_bodyid == obj_body).astype(np.int32),
        table_geom_id=mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, TABLE_GEOM),
        object_body_id=obj_body,
        robot_qpos_adr=model.jnt_qposadr[jadr].astype(np.int32),
        object_qpos_adr=int(model.jnt_qposadr[free_id]) if free_id >= 0 else -1)


def _primitive_extent(p: Primitive, rot: np.ndarray, pos: np.ndarray,
                      shoulder: np.ndarray) -> tuple[float, float]:
    """Lowest world z of a primitive and a lower bound on its distance to the shoulder."""
    if p.type not in _TYPES:
        raise ValueError(f"unknown primitive type {p.type!r}; known: {tuple(_TYPES)}")
    nsize = _TYPES[p.type][1]
    size = _vector(p.size, nsize, f"{p.type} size")
    if np.any(size <= 0):
        raise ValueError(f"{p.type} size must be positive, got {tuple(size)}")
    local = np.zeros(9)
    mujoco.mju_quat2Mat(local, _vector(p.quat, 4, "primitive quat"))
    r = rot @ local.reshape(3, 3)                  # primitive axes in the world
    c = rot @ _vector(p.pos, 3, "primitive pos") + pos
    down = np.abs(r[2])                            # |z-components| of the axes
    if p.type == "sphere":
        depth, bound = size[0], size[0]
    elif p.type == "capsule":
        depth, bound = size[1] * down[2] + size[0], size[1] + size[0]
    elif p.type == "cylinder":
        disc = size[0] * np.sqrt(max(0.0, 1.0 - down[2] ** 2))
        depth, bound = size[1] * down[2] + disc, np.hypot(size[0], size[1])
    else:  # box
        depth, bound = down @ size, np.linalg.norm(size)
    return float(c[2] - depth), float(np.linalg.norm(c - shoulder) - bound)


def _vector(x, size: int, what: str) -> np.ndarray:
    x = np.asarray(x, dtype=float)
    if x.shape != (size,) or not np.all(np.isfinite(x)):
        raise ValueError(f"{what} must be {size} finite numbers, got {x!r}")
    return x
