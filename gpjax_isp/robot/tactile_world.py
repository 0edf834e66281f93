"""A simulated tactile world: hidden objects that the robot can only touch (thesis 7.1.4).

The planner never sees the object (an :class:`~gpjax_isp.robot.environment.Environment`).
It gets one fictive contact (a point and an outward normal on the object) and learns the
rest by touch: a trajectory is played kinematically in MuJoCo C until any robot geom
touches the object (the whole robot surface is a sensor), else the fingers close; each
contact is a surface point and normal for the GPISP; the arm goes back along the
executed path (Algorithm 2).

Notation:
    n = 14   robot configuration q (see :mod:`gpjax_isp.robot.model`); T + 1 trajectory rows.
    K        contacts at one configuration.
    p, n     contact point on the object's surface and its outward unit normal.

Contacts. ``mj_kinematics`` + ``mj_collision`` give MuJoCo contacts with
``frame[:3]`` the normal from geom1 to geom2, ``pos`` the midpoint between the two
surfaces and ``dist`` < 0 their penetration. The outward normal of the object is
``frame[:3]`` when the object is geom1 and ``-frame[:3]`` when it is geom2; in both cases
the point on the object's surface is ``pos - n dist / 2``. A trajectory is interpolated
linearly in q with ``substeps`` configurations per segment; at the first configuration
in contact, the contact moment is refined by bisection on the interpolation parameter
(``refine`` halvings), so the penetration is negligible and the contact lies on the
surface. Table contacts are never object contacts: they are reported apart (and stop
the motion unless ``stop_on_table=False``); robot-robot contacts stop ``close_fingers``.

Noise (``point_noise_std`` sigma_p in metres, ``normal_noise_std`` sigma_n in radians):

    p~ = p + sigma_p e,               e ~ N(0, I_3)
    n~ = (n + sigma_n t) / |n + sigma_n t|,   t = e' - <e', n> n,  e' ~ N(0, I_3)

so each tangential component of the normal turns by about sigma_n (rms angle
sqrt(2) sigma_n for small sigma_n). The noise draws come from the world's seeded
generator: a world is deterministic given its seed and its call sequence.

Everything runs on the host with MuJoCo C (a contact check takes a few microseconds).
"""

from __future__ import annotations

from typing import NamedTuple

import mujoco
import numpy as np

from gpjax_isp.robot.environment import Environment
from gpjax_isp.robot.model import Robot, load_robot
from gpjax_isp.robot.scene import build_scene

__all__ = [
    "FINGERS",
    "PlayResult",
    "TactileWorld",
    "Touches",
]


FINGERS = (1, 2, 3)
_NO_GEOMS = np.zeros(0, int)


class Touches(NamedTuple):
    """The robot's contacts at one configuration (not :class:`gpjax_isp.io.contacts.Contacts`,
    a contact file).

    Attributes:
        points: (K, 3) contact points on the object's surface (with noise, if any).
        normals: (K, 3) outward unit normals of the object (with noise, if any).
        true_points: (K, 3) the points without noise.
        true_normals: (K, 3) the normals without noise.
        geoms: (K,) robot geom ids touching the object.
        object_geoms: (K,) object geom ids.
        depth: (K,) penetration (m, >= 0) of the MuJoCo contacts.
        table_points: (Kt, 3) robot-table contact points (on the table top).
        table_geoms: (Kt,) robot geom ids touching the table.
        self_pairs: (Ks, 2) robot geom id pairs in contact with each other.
    """
    points: np.ndarray
    normals: np.ndarray
    true_points: np.ndarray
    true_normals: np.ndarray
    geoms: np.ndarray
    object_geoms: np.ndarray
    depth: np.ndarray
    table_points: np.ndarray
    table_geoms: np.ndarray
    self_pairs: np.ndarray


class PlayResult(NamedTuple):
    """What a played motion found.

    Attributes:
        contact: True when the motion stopped at an object contact.
        reason: 'object', 'table', 'self' (robot-robot, ``close_fingers``) or 'end'.
        points, normals: (K, 3) object contacts at the stop (noisy if configured); K = 0
            without an object contact. Use them as GPISP observations.
        true_points, true_normals: (K, 3) the same without noise.
        geoms: (K,) robot geom ids of the object contacts; ``geom_names`` their names.
        geom_names: tuple of K names (e.g. 'hand_f1_dist').
        table_points: (Kt, 3) robot-table contacts at the stop.
        table_geoms: (Kt,) robot geom ids touching the table at the stop.
        step: index of the stopping configuration in ``path`` (``len(path) - 1``).
        time: trajectory time of the stop in segments (0..T; row t of the trajectory is
            time t).
        path: (L, n) executed configurations, from the start up to and including the stop.
        q: (n,) the configuration at the stop (``path[-1]``).
    """
    contact: bool
    reason: str
    points: np.ndarray
    normals: np.ndarray
    true_points: np.ndarray
    true_normals: np.ndarray
    geoms: np.ndarray
    geom_names: tuple
    table_points: np.ndarray
    table_geoms: np.ndarray
    step: int
    time: float
    path: np.ndarray
    q: np.ndarray


class TactileWorld:
    """Robot, table and a hidden, fixed object in MuJoCo C, played kinematically.

    Args:
        env: the Environment (object and pose).
        robot: the robot (default :func:`load_robot`).
        point_noise_std: sigma_p (m), standard deviation of each point coordinate.
        normal_noise_std: sigma_n (rad), angular standard deviation per tangent direction.
        seed: seed of the noise generator.
        refine: bisection halvings at the contact moment.

    Attributes:
        env, robot, scene (:class:`gpjax_isp.robot.scene.Scene`), model (MjModel), data (MjData).

    Raises:
        ValueError: for negative noise or an object outside the workspace.
    """

    def __init__(self, env: Environment, *, robot: Robot | None = None,
                 point_noise_std: float = 0.0, normal_noise_std: float = 0.0, seed: int = 0,
                 refine: int = 30):
        if not (point_noise_std >= 0 and normal_noise_std >= 0):
            raise ValueError(f"noise must be >= 0, got point_noise_std={point_noise_std!r}, "
                             f"normal_noise_std={normal_noise_std!r}")
        if not isinstance(refine, (int, np.integer)) or refine < 0:
            raise ValueError(f"refine must be an int >= 0, got {refine!r}")
        self.env = env
        self.robot = load_robot() if robot is None else robot
        self.scene = build_scene(env.primitives, env.position, env.quat, robot=self.robot)
        self.model = self.scene.model
        self.data = mujoco.MjData(self.model)
        self.point_noise_std = float(point_noise_std)
        self.normal_noise_std = float(normal_noise_std)
        self.refine = int(refine)
        self.rng = np.random.default_rng(seed)
        self._robot_geoms = set(self.scene.robot_geom_ids.tolist())
        self._object_geoms = set(self.scene.object_geom_ids.tolist())
        self._table = int(self.scene.table_geom_id)
        self._is_robot = np.zeros(self.model.ngeom, bool)
        self._is_robot[self.scene.robot_geom_ids] = True
        self._is_object = np.zeros(self.model.ngeom, bool)
        self._is_object[self.scene.object_geom_ids] = True
        self._qpos0 = self.model.qpos0.copy()
        self._adr = self.scene.robot_qpos_adr
        self._coupling = self.robot.coupling
        self._finger_geoms = {f: frozenset(int(g) for g in self.scene.robot_geom_ids
                                           if self.geom_name(g) in (f"hand_f{f}_prox", f"hand_f{f}_dist"))
                              for f in FINGERS}

    # ------------------------------------------------------------- basics
    def reset_noise(self, seed: int) -> None:
        """Restarts the noise generator."""
        self.rng = np.random.default_rng(seed)

    def geom_name(self, geom: int) -> str:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_GEOM, int(geom)) or ""

    def _set(self, q) -> None:
        qpos = self._qpos0.copy()
        qpos[self._adr] = self._coupling @ q
        self.data.qpos[:] = qpos
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_collision(self.model, self.data)

    def _touching(self, q) -> tuple[np.ndarray, np.ndarray, frozenset]:
        """(robot geoms touching the object, robot geoms touching the table, robot-robot
        geom pairs) at q."""
        self._set(q)
        ncon = self.data.ncon
        if ncon == 0:
            return _NO_GEOMS, _NO_GEOMS, frozenset()
        # struct-of-arrays access: slicing data.contact builds ncon Python objects
        geom = np.asarray(self.data.contact.geom[:ncon])
        r = self._is_robot[geom]
        o = self._is_object[geom]
        t = geom == self._table
        obj = np.concatenate([geom[r[:, 0] & o[:, 1], 0], geom[r[:, 1] & o[:, 0], 1]])
        table = np.concatenate([geom[r[:, 0] & t[:, 1], 0], geom[r[:, 1] & t[:, 0], 1]])
        both = r[:, 0] & r[:, 1]
        pairs = frozenset((int(min(a, b)), int(max(a, b))) for a, b in geom[both])
        return obj, table, pairs

    def _events(self, q) -> tuple[bool, bool, frozenset]:
        """(object contact, table contact, robot-robot geom pairs) at q."""
        obj, table, pairs = self._touching(q)
        return bool(len(obj)), bool(len(table)), pairs

    def contacts(self, q, *, noise: bool = True) -> Touches:
        """All robot contacts at configuration q.

        Args:
            q: (n,) configuration.
            noise: add the configured noise to the object contacts.

        Returns:
            Touches.
        """
        q = self.robot.check_q(q)
        self._set(q)
        pts, nrm, geoms, ogeoms, depth = [], [], [], [], []
        tpts, tgeoms, pairs = [], [], []
        for c in self.data.contact[:self.data.ncon]:
            g1, g2 = int(c.geom1), int(c.geom2)
            frame = np.array(c.frame[:3])
            r1, r2 = g1 in self._robot_geoms, g2 in self._robot_geoms
            if r1 and g2 in self._object_geoms:
                n, rg, og = -frame, g1, g2            # object is geom2
            elif r2 and g1 in self._object_geoms:
                n, rg, og = frame, g2, g1             # object is geom1
            elif (r1 and g2 == self._table) or (r2 and g1 == self._table):
                tpts.append(np.array(c.pos))
                tgeoms.append(g1 if r1 else g2)
                continue
            elif r1 and r2:
                pairs.append((g1, g2))
                continue
            else:
                continue
            n = n / np.linalg.norm(n)
            pts.append(np.array(c.pos) - n * c.dist / 2)
            nrm.append(n)
            geoms.append(rg)
            ogeoms.append(og)
            depth.append(max(0.0, -float(c.dist)))
        true_p = np.reshape(np.asarray(pts, float), (-1, 3))
        true_n = np.reshape(np.asarray(nrm, float), (-1, 3))
        noisy_p, noisy_n = self._noisy(true_p, true_n) if noise else (true_p, true_n)
        return Touches(noisy_p, noisy_n, true_p, true_n, np.asarray(geoms, int),
                        np.asarray(ogeoms, int), np.asarray(depth, float),
                        np.reshape(np.asarray(tpts, float), (-1, 3)),
                        np.asarray(tgeoms, int), np.reshape(np.asarray(pairs, int), (-1, 2)))

    def _noisy(self, p, n):
        k = len(p)
        if k == 0 or (self.point_noise_std == 0 and self.normal_noise_std == 0):
            return p.copy(), n.copy()
        p = p + self.point_noise_std * self.rng.normal(size=(k, 3))
        e = self.rng.normal(size=(k, 3))
        t = e - np.sum(e * n, 1, keepdims=True) * n
        n = n + self.normal_noise_std * t
        return p, n / np.linalg.norm(n, axis=1, keepdims=True)

    # ------------------------------------------------------------- motions
    def _check_path(self, trajectory) -> np.ndarray:
        traj = np.asarray(trajectory, dtype=float)
        n = self.robot.n
        if traj.ndim != 2 or traj.shape[1] != n or traj.shape[0] < 1:
            raise ValueError(f"trajectory must have shape (T + 1, {n}) with T >= 0, got "
                             f"{traj.shape}")
        if not np.all(np.isfinite(traj)):
            raise ValueError("trajectory must be finite")
        return traj

    def _run(self, traj, substeps, stop_on_table, stop_on_self) -> PlayResult:
        # robot-robot contacts present at the start (e.g. touching pads) do not count
        ignored = self._events(traj[0])[2] if stop_on_self else frozenset()

        def stops(q):
            obj, table, pairs = self._events(q)
            return obj or (table and stop_on_table) or (stop_on_self and bool(pairs - ignored))

        path = [traj[0]]
        t_stop, q_stop = 0.0, traj[0]
        stopped = stops(traj[0])
        if not stopped:
            for t in range(len(traj) - 1):
                a, b = traj[t], traj[t + 1]
                for k in range(1, substeps + 1):
                    s = k / substeps
                    q = a + s * (b - a)
                    if stops(q):
                        lo, hi = (k - 1) / substeps, s
                        for _ in range(self.refine):
                            mid = 0.5 * (lo + hi)
                            if stops(a + mid * (b - a)):
                                hi = mid
                            else:
                                lo = mid
                        q_stop, t_stop, stopped = a + hi * (b - a), t + hi, True
                        break
                    path.append(q)
                if stopped:
                    path.append(q_stop)
                    break
            else:
                q_stop, t_stop = traj[-1], float(len(traj) - 1)
        c = self.contacts(q_stop)
        if len(c.geoms):
            reason = "object"
        elif stopped and len(c.table_geoms) and stop_on_table:
            reason = "table"
        elif stopped and stop_on_self:
            reason = "self"
        else:
            reason = "end"
        return self._result(c, reason, path, t_stop)

    def _result(self, c: Touches, reason: str, path, time: float) -> PlayResult:
        path = np.asarray(path)
        return PlayResult(
            contact=reason == "object", reason=reason, points=c.points, normals=c.normals,
            true_points=c.true_points, true_normals=c.true_normals, geoms=c.geoms,
            geom_names=tuple(self.geom_name(g) for g in c.geoms),
            table_points=c.table_points, table_geoms=c.table_geoms,
            step=len(path) - 1, time=float(time), path=path, q=path[-1].copy())

    def play(self, trajectory, *, substeps: int = 10, stop_on_table: bool = True
             ) -> PlayResult:
        """Moves the robot along a trajectory until it touches the object.

        The robot is set kinematically (no dynamics) to the rows of the trajectory and
        ``substeps`` linear interpolants per segment; at the first configuration in
        contact the moment is refined by bisection (module docstring).

        Args:
            trajectory: (T + 1, n) configurations, the start first.
            substeps: configurations checked per segment (>= 1); the step between two
                checks must be shorter than the thinnest part that could be passed
                through (a few mm of robot motion is safe).
            stop_on_table: stop at a table contact too (reason 'table').

        Returns:
            PlayResult (reason 'object', 'table' or 'end').

        Raises:
            ValueError: for a trajectory of the wrong shape or substeps < 1.
        """
        traj = self._check_path(trajectory)
        if not isinstance(substeps, (int, np.integer)) or substeps < 1:
            raise ValueError(f"substeps must be an int >= 1, got {substeps!r}")
        return self._run(traj, int(substeps), stop_on_table, False)

    def closed_configuration(self, q) -> np.ndarray:
        """q with every finger flexion (prox and dist) at its upper limit."""
        q = self.robot.check_q(q).copy()
        flexion = self.robot.layout.flexion
        q[flexion] = self.robot.q_limits[flexion, 1]
        return q

    def close_fingers(self, q, *, steps: int = 60, stop_on_table: bool = True
                      ) -> PlayResult:
        """Flexes all fingers together towards closed until the hand touches the object.

        The finger flexion entries move linearly from q to their upper limits in
        ``steps`` steps (arm and knuckle rotation fixed); the motion stops at the first
        object contact (reason 'object'), at a robot-robot contact ('self'), at a table
        contact ('table', unless ``stop_on_table=False``) or at the limits ('end').

        Args:
            q: (n,) start configuration (e.g. ``play(...).q``).
            steps: configurations checked along the closing motion (>= 1).
            stop_on_table: as in :meth:`play`.

        Returns:
            PlayResult; ``path`` holds the closing motion.

        Raises:
            ValueError: for q of the wrong shape or steps < 1.
        """
        if not isinstance(steps, (int, np.integer)) or steps < 1:
            raise ValueError(f"steps must be an int >= 1, got {steps!r}")
        q = self.robot.check_q(q)
        return self._run(np.stack([q, self.closed_configuration(q)]), int(steps),
                         stop_on_table, True)

    def finger_of(self, geom: int) -> int:
        """The finger (1, 2, 3) whose proximal or distal link is ``geom``, else 0."""
        return next((f for f, gs in self._finger_geoms.items() if int(geom) in gs), 0)

    def close_each_finger(self, q, *, steps: int = 60, refine: int = 20,
                          stop_on_table: bool = True) -> PlayResult:
        """Guarded closing of every finger on its own, as a hand with tactile fingertips.

        From q each finger's flexion entries (proximal and distal) move linearly to their
        upper limits in ``steps`` steps, the arm, the spread and the fingers that already
        touch the object held fixed. A finger stops at its own first object contact
        (refined by ``refine`` halvings of the last step), before a step that would
        make it touch the table (unless ``stop_on_table=False``) or another robot part
        that it did not touch at q, or at its limit. Contacts made at q (e.g. the first
        contact of :meth:`play`) are kept.

        Args:
            q: (n,) start configuration (e.g. ``play(...).q``).
            steps: steps of each finger from q to closed (>= 1).
            refine: bisection halvings at a finger's contact.
            stop_on_table: as in :meth:`play`.

        Returns:
            PlayResult at the final configuration: every object contact there (any robot
            geom, ``geom_names`` say which); ``path`` the closing motion (L, n), ``time``
            the largest fraction of its closing motion a finger went (0..1); reason
            'object' with any object contact, else 'self' or 'table' when a finger
            stopped at one, else 'end'.

        Raises:
            ValueError: for q of the wrong shape, steps < 1 or refine < 0.
        """
        for name, v, low in (("steps", steps, 1), ("refine", refine, 0)):
            if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
                raise ValueError(f"{name} must be an int >= {low}, got {v!r}")
        start = self.robot.check_q(q)
        closed = self.closed_configuration(start)
        layout = self.robot.layout
        joints = {f: [layout.proximal(f), layout.distal(f)] for f in FINGERS}
        obj, _, ignored = self._touching(start)
        active = [f for f in FINGERS if not self._finger_geoms[f] & set(obj.tolist())]
        blocked = set()
        reached = dict.fromkeys(FINGERS, 0.0)

        def at(qq, f, s):
            out = qq.copy()
            out[joints[f]] = start[joints[f]] + s * (closed[joints[f]] - start[joints[f]])
            return out

        def touches(qq, f):
            return bool(self._finger_geoms[f] & set(self._touching(qq)[0].tolist()))

        current, path = start.copy(), [start.copy()]
        for k in range(1, steps + 1):
            if not active:
                break
            s = k / steps
            for f in list(active):
                trial = at(current, f, s)
                obj, table, pairs = self._touching(trial)
                mine = self._finger_geoms[f]
                on_table = stop_on_table and bool(mine & set(table.tolist()))
                if mine & set(obj.tolist()):
                    lo, hi = (k - 1) / steps, s
                    for _ in range(refine):
                        mid = 0.5 * (lo + hi)
                        lo, hi = (lo, mid) if touches(at(current, f, mid), f) else (mid, hi)
                    current, reached[f] = at(current, f, hi), hi
                    active.remove(f)
                elif on_table or any(a in mine or b in mine for a, b in pairs - ignored):
                    blocked.add("table" if on_table else "self")
                    active.remove(f)
                else:
                    current, reached[f] = trial, s
            path.append(current.copy())
        c = self.contacts(current)
        reason = ("object" if len(c.geoms) else "self" if "self" in blocked
                  else "table" if "table" in blocked else "end")
        return self._result(c, reason, path, max(reached.values()))

    @staticmethod
    def retract(executed_path) -> np.ndarray:
        """The executed path reversed (from the stop back to the start); (L, n)."""
        path = np.asarray(executed_path, dtype=float)
        if path.ndim != 2 or path.shape[0] < 1:
            raise ValueError(f"executed_path must have shape (L, n), got {path.shape}")
        return path[::-1].copy()
