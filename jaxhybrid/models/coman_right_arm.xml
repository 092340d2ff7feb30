<!--
  COMAN (IIT) waist (3 DoF) + right arm (7 DoF) + right-hand frame site, kinematics only.
  Link origins, joint axes and position limits copied from IIT's coman_urdf
  (ADVRHumanoids/iit-coman-ros-pkg a16270bc6d45, BSD-3-Clause, expanded coman.urdf.xacro), joints
  WaistLat..RWrj2 and the fixed joint r_handj (RWrMot3 -> RSoftHand, z -0.07).
  The world frame of this model IS the URDF's Waist / base_link frame (they coincide in the URDF).
  Every URDF joint origin has rpy = 0, so each body is a pure translation of its parent.
  Inertias are placeholders (MuJoCo needs positive mass on moving bodies); use for kinematics only.
-->
<mujoco model="coman_right_arm">
  <compiler angle="radian" autolimits="true"/>
  <default>
    <joint type="hinge" limited="true"/>
  </default>
  <worldbody>
    <body name="Waist">
      <body name="DWL" pos="0.020281504 0 0.11912053">
        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
        <joint name="WaistLat" axis="0.93969262078 0 0.34202014332" range="-0.5236 0.5235"/>
        <body name="DWS" pos="0 0 0">
          <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
          <joint name="WaistSag" axis="0 1 0" range="-0.3491 0.8727"/>
          <body name="DWYTorso" pos="0 0 0.04749999">
            <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
            <joint name="WaistYaw" axis="0 0 1" range="-1.3963 1.3962"/>
            <body name="RShp" pos="-0.014976504 -0.0825 0.15770847">
              <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
              <joint name="RShSag" axis="0 1 0" range="-3.4034 1.6581"/>
              <body name="RShr" pos="0 -0.0733 0">
                <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                <joint name="RShLat" axis="1 0 0" range="-2.094 0.31415"/>
                <body name="RShy" pos="0 0 -0.04480847">
                  <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                  <joint name="RShYaw" axis="0 0 1" range="-1.5708 1.5708"/>
                  <body name="RElb" pos="0.015 0 -0.13519153">
                    <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                    <joint name="RElbj" axis="0 1 0" range="-2.3562 0"/>
                    <body name="RForearm" pos="-0.015 0 -0.1078">
                      <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                      <joint name="RForearmPlate" axis="0 0 1" range="-1.5708 1.5708"/>
                      <body name="RWrMot2" pos="0 0 -0.08688">
                        <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                        <joint name="RWrj1" axis="0 1 0" range="-0.524 0.524"/>
                        <body name="RWrMot3" pos="0 0 0">
                          <inertial pos="0 0 0" mass="0.1" diaginertia="1e-4 1e-4 1e-4"/>
                          <joint name="RWrj2" axis="1 0 0" range="-1.395 0.785375"/>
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
