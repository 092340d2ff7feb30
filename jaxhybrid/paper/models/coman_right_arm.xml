<!--
  COMAN (IIT) waist (3 DoF) + right arm (7 DoF) + right-hand frame site, kinematics only.
  Link origins, joint axes and position limits copied from IIT's coman_urdf
  (ADVRHumanoids/iit-coman-ros-pkg a16270bc6d45, BSD-3-Clause, expanded coman.urdf.xacro), joints
  WaistLat..RWrj2 and the fixed joint r_handj (RWrMot3 -> RSoftHand, z -0.07).
  The world frame of this model IS the URDF's Waist / base_link frame (they coincide in the URDF).
  Every URDF joint origin has rpy = 0, so each body is a pure translation of its parent.
  Inertias are placeholders (MuJoCo needs positive mass on moving bodies); use for kinematics only.
  Visual geometry (class "visual": capsules along the links, a hand, a simple torso and pelvis) is for
  rendering only: contype/conaffinity 0 (no contacts), density 0 and explicit inertials on every
  moving body (no effect on mass or inertia), group 2; it does not change any joint or frame
  (tests/test_render.py checks FK and Jacobians against the model with these geoms removed).
-->
<mujoco model="coman_right_arm">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <joint type="hinge" limited="true"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" density="0" group="2" rgba="0.72 0.74 0.78 1"/>
    </default>
  </default>
  <visual>
    <global offwidth="1920" offheight="1080"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.55 0.55 0.55" specular="0.1 0.1 0.1"/>
  </visual>
  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.96 0.97 0.98" rgb2="0.78 0.82 0.87" width="32" height="192"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.74 0.76 0.79" width="256" height="256"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0"/>
  </asset>
  <worldbody>
    <light name="key" pos="1.2 -1.0 2.0" dir="-0.5 0.4 -1" diffuse="0.8 0.8 0.8"/>
    <light name="fill" pos="-1.0 1.0 1.5" dir="0.5 -0.5 -1" diffuse="0.35 0.35 0.35"/>
    <geom name="floor" class="visual" type="plane" pos="0 0 -0.55" size="1.5 1.5 0.05" material="floor" rgba="1 1 1 1"/>
    <body name="Waist">
      <geom name="v_pelvis" class="visual" type="box" pos="0 0 0.02" size="0.06 0.11 0.05" rgba="0.45 0.47 0.52 1"/>
      <geom name="v_leg_r" class="visual" type="capsule" fromto="0 -0.065 -0.03 0 -0.065 -0.5" size="0.035" rgba="0.45 0.47 0.52 1"/>
      <geom name="v_leg_l" class="visual" type="capsule" fromto="0 0.065 -0.03 0 0.065 -0.5" size="0.035" rgba="0.45 0.47 0.52 1"/>
      <body name="DWL" pos="0.020281504 0 0.11912053">
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
        <joint name="WaistLat" axis="0.93969262078 0 0.34202014332" range="-0.5236 0.5235"/>
        <geom name="v_waist" class="visual" type="capsule" fromto="0 0 -0.05 0 0 0.04" size="0.04" rgba="0.45 0.47 0.52 1"/>
        <body name="DWS" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
          <joint name="WaistSag" axis="0 1 0" range="-0.3491 0.8727"/>
          <body name="DWYTorso" pos="0 0 0.04749999">
            <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
            <joint name="WaistYaw" axis="0 0 1" range="-1.3963 1.3962"/>
            <geom name="v_torso" class="visual" type="box" pos="-0.015 0 0.09" size="0.055 0.085 0.085"/>
            <geom name="v_chest" class="visual" type="capsule" fromto="-0.015 -0.085 0.155 -0.015 0.085 0.155" size="0.03"/>
            <geom name="v_neck" class="visual" type="capsule" fromto="-0.015 0 0.17 -0.015 0 0.23" size="0.02"/>
            <geom name="v_head" class="visual" type="sphere" pos="-0.005 0 0.29" size="0.065"/>
            <geom name="v_arm_l" class="visual" type="capsule" fromto="-0.015 0.16 0.155 -0.015 0.16 -0.07" size="0.03" rgba="0.62 0.64 0.68 1"/>
            <body name="RShp" pos="-0.014976504 -0.0825 0.15770847">
              <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
              <joint name="RShSag" axis="0 1 0" range="-3.4034 1.6581"/>
              <geom name="v_shoulder" class="visual" type="capsule" fromto="0 0 0 0 -0.0733 0" size="0.035"/>
              <body name="RShr" pos="0 -0.0733 0">
                <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                <joint name="RShLat" axis="1 0 0" range="-2.094 0.31415"/>
                <geom name="v_shoulder_lat" class="visual" type="capsule" fromto="0 0 0 0 0 -0.0448" size="0.032"/>
                <body name="RShy" pos="0 0 -0.04480847">
                  <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                  <joint name="RShYaw" axis="0 0 1" range="-1.5708 1.5708"/>
                  <geom name="v_upper_arm" class="visual" type="capsule" fromto="0 0 0 0.015 0 -0.135" size="0.03" rgba="0.2 0.45 0.8 1"/>
                  <body name="RElb" pos="0.015 0 -0.13519153">
                    <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                    <joint name="RElbj" axis="0 1 0" range="-2.3562 0"/>
                    <geom name="v_elbow" class="visual" type="sphere" size="0.032"/>
                    <geom name="v_forearm_a" class="visual" type="capsule" fromto="0 0 0 -0.015 0 -0.1078" size="0.027" rgba="0.2 0.45 0.8 1"/>
                    <body name="RForearm" pos="-0.015 0 -0.1078">
                      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                      <joint name="RForearmPlate" axis="0 0 1" range="-1.5708 1.5708"/>
                      <geom name="v_forearm_b" class="visual" type="capsule" fromto="0 0 0 0 0 -0.08688" size="0.025" rgba="0.2 0.45 0.8 1"/>
                      <body name="RWrMot2" pos="0 0 -0.08688">
                        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                        <joint name="RWrj1" axis="0 1 0" range="-0.524 0.524"/>
                        <body name="RWrMot3" pos="0 0 0">
                          <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                          <joint name="RWrj2" axis="1 0 0" range="-1.395 0.785375"/>
                          <geom name="v_wrist" class="visual" type="sphere" size="0.024"/>
                          <geom name="v_palm" class="visual" type="box" pos="0 0 -0.045" size="0.012 0.03 0.035" rgba="0.9 0.75 0.3 1"/>
                          <geom name="v_fingers" class="visual" type="capsule" fromto="0 0 -0.08 0 0 -0.1" size="0.022" rgba="0.9 0.75 0.3 1"/>
                          <geom name="v_thumb" class="visual" type="capsule" fromto="0.012 -0.025 -0.03 0.03 -0.03 -0.06" size="0.009" rgba="0.9 0.75 0.3 1"/>
                          <site name="right_hand" pos="0 0 -0.07" size="0.01"/>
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
</mujoco>
