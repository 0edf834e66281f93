<!--
  gpjax_isp robot: a 7-dof arm in the spirit of the Schunk LWA with a 3-finger hand in
  the spirit of the Schunk SDH, next to a table.

  Frames and units (metres, radians, kilograms):
    world  x forward (towards the table), y left, z up; z = 0 is the table top.
    table  box, top at z = 0, x in [0.25, 1.05], y in [-0.60, 0.60], 5 cm thick.
    base   on a pedestal beside the table (visual only), mounted at the world origin.
  Arm (q[0:7]): alternating roll (z) / pitch (y) axes like a human arm; at q = 0 the arm
  points straight up. Shoulder (arm_j2) 0.30 m above the base, elbow (arm_j4) 0.35 m
  further, wrist (arm_j6) 0.33 m further, palm surface 0.20 m beyond the wrist: the palm
  site reaches 0.88 m from the shoulder, the fingertips about 1.0 m.
  Hand (q[7:14]): [coupled_rotation, f1_prox, f1_dist, f2_prox, f2_dist, f3_prox, f3_dist].
  Fingers 1 and 2 sit on knuckles that turn about the palm normal in opposite directions
  (f1_base = +c, f2_base = -c; c = 0: both oppose the thumb, c = pi/3: three fingers at
  120 degrees, c = pi/2: fingers 1 and 2 face each other). The coupling lives in
  gpjax_isp.robot (q -> qpos), not in an equality constraint. Positive flexion closes a
  finger (curls it towards the palm axis).
  Collision geometry: capsules and spheres only, named arm_* (group 1) and hand_* (group 2);
  the table (named table, group 0 so that default renderers show it) is a box. arm_link7
  (flange roll) carries no geometry of its own: the wrist capsule of arm_link6 covers it.
  Contacts excluded because the bodies touch by construction: arm_base / arm_link1 (the
  base is welded to the world, so MuJoCo's parent filter does not apply) and the palm /
  the knuckle-mounted proximal links of fingers 1 and 2.
  Physics: position actuators on all 15 hinges (ctrl = qpos target, ranges from the
  joints), gravity compensation on the robot bodies, total robot mass about 16.6 kg
  (hand about 1.9 kg).
  Home (keyframe "home"): palm 0.29 m above the table, 0.55 m in front, facing down;
  fingers at 120 degrees, proximal -0.3, distal 0.6 (half open).
  Sites: palm (power-grasp centre on the palm surface, z out of the palm), precision
  (0.14 m ahead of the palm along palm z), tip1..tip3 (fingertip pads, z out of the pad,
  towards the inside of the grasp when the fingers flex).
-->
<mujoco model="gpjax_isp_lwa_sdh">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.002" integrator="implicitfast"/>

  <default>
    <geom contype="1" conaffinity="1" condim="3" friction="1 0.005 0.0001"/>
    <default class="arm">
      <joint type="hinge" damping="15" armature="0.1" range="-2.9 2.9"/>
      <geom type="capsule" group="1" rgba="0.75 0.75 0.78 1"/>
      <position kp="600" inheritrange="1"/>
      <default class="arm_pitch">
        <joint axis="0 1 0" range="-2.0 2.0"/>
      </default>
      <default class="arm_roll">
        <joint axis="0 0 1"/>
      </default>
    </default>
    <default class="hand">
      <joint type="hinge" damping="0.05" armature="0.002" range="-1.5708 1.5708"/>
      <geom type="capsule" group="2" rgba="0.25 0.3 0.35 1"/>
      <position kp="5" inheritrange="1"/>
      <default class="flex">
        <joint axis="0 1 0"/>
      </default>
      <default class="knuckle">
        <joint axis="0 0 1"/>
        <geom type="sphere" size="0.016" mass="0.08"/>
      </default>
      <default class="tip">
        <!-- site z = distal-link x: out of the pad, towards the grasp -->
        <site type="sphere" size="0.004" quat="0.70710678 0 0.70710678 0" rgba="1 0.2 0.2 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light pos="0.5 -0.5 2.0" dir="-0.2 0.2 -1"/>
    <geom name="table" type="box" pos="0.65 0 -0.025" size="0.40 0.60 0.025" group="0"
          rgba="0.55 0.42 0.3 1"/>
    <geom name="pedestal" type="box" pos="0 0 -0.375" size="0.12 0.12 0.375" group="0"
          contype="0" conaffinity="0" rgba="0.3 0.3 0.3 1"/>

    <body name="arm_base" pos="0 0 0" childclass="arm" gravcomp="1">
      <geom name="arm_base" fromto="0 0 0.04 0 0 0.10" size="0.07" mass="4.0"/>
      <body name="arm_link1" pos="0 0 0.12" gravcomp="1">
        <joint name="arm_j1" class="arm_roll"/>
        <geom name="arm_link1" fromto="0 0 0 0 0 0.12" size="0.065" mass="2.5"/>
        <body name="arm_link2" pos="0 0 0.18" gravcomp="1">
          <joint name="arm_j2" class="arm_pitch"/>
          <geom name="arm_link2" fromto="0 0 0 0 0 0.12" size="0.06" mass="2.0"/>
          <body name="arm_link3" pos="0 0 0.175" gravcomp="1">
            <joint name="arm_j3" class="arm_roll"/>
            <geom name="arm_link3" fromto="0 0 0 0 0 0.14" size="0.055" mass="1.8"/>
            <body name="arm_link4" pos="0 0 0.175" gravcomp="1">
              <joint name="arm_j4" class="arm_pitch"/>
              <geom name="arm_link4" fromto="0 0 0 0 0 0.12" size="0.05" mass="1.5"/>
              <body name="arm_link5" pos="0 0 0.165" gravcomp="1">
                <joint name="arm_j5" class="arm_roll"/>
                <geom name="arm_link5" fromto="0 0 0 0 0 0.09" size="0.045" mass="1.2"/>
                <body name="arm_link6" pos="0 0 0.165" gravcomp="1">
                  <joint name="arm_j6" class="arm_pitch"/>
                  <!-- wrist pitch module; it also covers the (roll-symmetric) flange roll module -->
                  <geom name="arm_link6" fromto="0 0 0 0 0 0.09" size="0.045" mass="1.2"/>
                  <body name="arm_link7" pos="0 0 0.06" gravcomp="1">
                    <joint name="arm_j7" class="arm_roll"/>
                    <inertial pos="0 0 0.02" mass="0.3" diaginertia="2e-4 2e-4 2e-4"/>

                    <!-- hand: palm frame = flange frame, z out of the palm -->
                    <body name="hand_palm" pos="0 0 0.04" childclass="hand" gravcomp="1">
                      <geom name="hand_palm" fromto="0 0 0.025 0 0 0.052" size="0.048"
                            mass="1.3"/>
                      <geom name="hand_f3_knuckle" class="knuckle" pos="-0.038 0 0.085"/>
                      <site name="palm" pos="0 0 0.1" type="sphere" size="0.005"
                            rgba="0.2 0.9 0.2 1"/>
                      <site name="precision" pos="0 0 0.24" type="sphere" size="0.005"
                            rgba="0.2 0.2 0.9 1"/>

                      <!-- finger 1: knuckle turned by +c; local x points inwards -->
                      <body name="hand_f1_knuckle" pos="0.019 0.033 0.085" quat="0 0 0 1"
                            gravcomp="1">
                        <joint name="f1_base" class="knuckle" range="0 1.5708"/>
                        <geom name="hand_f1_knuckle" class="knuckle"/>
                        <body name="hand_f1_prox" gravcomp="1">
                          <joint name="f1_prox" class="flex"/>
                          <geom name="hand_f1_prox" fromto="0 0 0 0 0 0.0865" size="0.011"
                                mass="0.12"/>
                          <body name="hand_f1_dist" pos="0 0 0.0865" gravcomp="1">
                            <joint name="f1_dist" class="flex"/>
                            <geom name="hand_f1_dist" fromto="0 0 0 0 0 0.058" size="0.01"
                                  mass="0.08"/>
                            <site name="tip1" class="tip" pos="0.01 0 0.05"/>
                          </body>
                        </body>
                      </body>

                      <!-- finger 2: knuckle turned by -c -->
                      <body name="hand_f2_knuckle" pos="0.019 -0.033 0.085" quat="0 0 0 1"
                            gravcomp="1">
                        <joint name="f2_base" class="knuckle" range="-1.5708 0"/>
                        <geom name="hand_f2_knuckle" class="knuckle"/>
                        <body name="hand_f2_prox" gravcomp="1">
                          <joint name="f2_prox" class="flex"/>
                          <geom name="hand_f2_prox" fromto="0 0 0 0 0 0.0865" size="0.011"
                                mass="0.12"/>
                          <body name="hand_f2_dist" pos="0 0 0.0865" gravcomp="1">
                            <joint name="f2_dist" class="flex"/>
                            <geom name="hand_f2_dist" fromto="0 0 0 0 0 0.058" size="0.01"
                                  mass="0.08"/>
                            <site name="tip2" class="tip" pos="0.01 0 0.05"/>
                          </body>
                        </body>
                      </body>

                      <!-- finger 3 (thumb): fixed base opposite fingers 1 and 2 -->
                      <body name="hand_f3_prox" pos="-0.038 0 0.085" gravcomp="1">
                        <joint name="f3_prox" class="flex"/>
                        <geom name="hand_f3_prox" fromto="0 0 0 0 0 0.0865" size="0.011"
                              mass="0.12"/>
                        <body name="hand_f3_dist" pos="0 0 0.0865" gravcomp="1">
                          <joint name="f3_dist" class="flex"/>
                          <geom name="hand_f3_dist" fromto="0 0 0 0 0 0.058" size="0.01"
                                mass="0.08"/>
                          <site name="tip3" class="tip" pos="0.01 0 0.05"/>
                        </body>
                      </body>
                    </body>
                  </body>
                </body>
              </body>
            </body>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <contact>
    <exclude body1="arm_base" body2="arm_link1"/>
    <exclude body1="hand_palm" body2="hand_f1_prox"/>
    <exclude body1="hand_palm" body2="hand_f2_prox"/>
  </contact>

  <actuator>
    <position name="arm_j1" joint="arm_j1" class="arm"/>
    <position name="arm_j2" joint="arm_j2" class="arm" kp="1200"/>
    <position name="arm_j3" joint="arm_j3" class="arm"/>
    <position name="arm_j4" joint="arm_j4" class="arm" kp="900"/>
    <position name="arm_j5" joint="arm_j5" class="arm"/>
    <position name="arm_j6" joint="arm_j6" class="arm"/>
    <position name="arm_j7" joint="arm_j7" class="arm"/>
    <position name="f1_base" joint="f1_base" class="hand"/>
    <position name="f1_prox" joint="f1_prox" class="hand"/>
    <position name="f1_dist" joint="f1_dist" class="hand"/>
    <position name="f2_base" joint="f2_base" class="hand"/>
    <position name="f2_prox" joint="f2_prox" class="hand"/>
    <position name="f2_dist" joint="f2_dist" class="hand"/>
    <position name="f3_prox" joint="f3_prox" class="hand"/>
    <position name="f3_dist" joint="f3_dist" class="hand"/>
  </actuator>

  <keyframe>
    <key name="home"
         qpos="0 0.7 0 1.1 0 1.34 0  1.0472 -0.3 0.6  -1.0472 -0.3 0.6  -0.3 0.6"
         ctrl="0 0.7 0 1.1 0 1.34 0  1.0472 -0.3 0.6  -1.0472 -0.3 0.6  -0.3 0.6"/>
  </keyframe>
</mujoco>
