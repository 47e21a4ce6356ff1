<!-- SR-ARM: a rigid link on a hinge, driven through a gearbox by a PM DC motor.
     q = 0 hangs straight down; the hinge axis is +y, so the link swings in the x-z plane.
     Values here are placeholders: srarm_twin.model applies a parameter set (TwinParams)
     through mujoco.MjSpec, by element name. -->
<mujoco model="srarm">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.81"/>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1"/>
    </default>
  </default>

  <asset>
    <material name="link_metal" rgba="0.85 0.45 0.10 1" specular="0.5" shininess="0.6"/>
    <material name="housing" rgba="0.25 0.27 0.30 1" specular="0.3" shininess="0.3"/>
    <material name="tip" rgba="0.70 0.10 0.10 1" specular="0.4"/>
  </asset>

  <worldbody>
    <body name="base" pos="0 0 0.55">
      <geom name="motor_housing" class="visual" type="cylinder" size="0.035 0.04"
            pos="0 0.06 0" zaxis="0 1 0" material="housing"/>
      <geom name="shaft" class="visual" type="cylinder" size="0.006 0.03"
            pos="0 0.02 0" zaxis="0 1 0" material="housing"/>
      <body name="link">
        <joint name="hinge" type="hinge" axis="0 1 0"/>
        <inertial pos="0 0 -0.15" mass="0.2" diaginertia="1.5e-3 1.5e-3 1e-6"/>
        <geom name="bar" class="visual" type="box" size="0.003 0.0125 0.15" pos="0 0 -0.15"
              material="link_metal"/>
        <geom name="hub" class="visual" type="cylinder" size="0.018 0.008" zaxis="0 1 0"
              material="link_metal"/>
        <site name="tip" pos="0 0 -0.3" size="0.005"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <dcmotor name="motor" joint="hinge" gear="1" resistance="1" motorconst="0.01 0.01"/>
  </actuator>

  <sensor>
    <jointpos name="angle" joint="hinge"/>
    <jointvel name="velocity" joint="hinge"/>
    <actuatorfrc name="motor_force" actuator="motor"/>
    <jointactuatorfrc name="joint_torque" joint="hinge"/>
  </sensor>
</mujoco>
