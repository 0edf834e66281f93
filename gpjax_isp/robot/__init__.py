"""Robot layer: the arm-and-hand model and its joint layout (:mod:`.model`), its world frames
(:mod:`.frames`: the kinematic tree, checked against MJX and MuJoCo C) and kinematics
(:mod:`.kinematics`), MuJoCo scenes (:mod:`.scene`), hidden objects (:mod:`.objects`), the
tactile world that plays trajectories until contact (:mod:`.tactile_world`) and the grasp
check (:mod:`.grasp_check`). Everything here imports MuJoCo; nothing below it does."""

from gpjax_isp.robot.model import Robot, load_robot

__all__ = ["Robot", "load_robot"]
