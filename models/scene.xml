<!-- The SR-ARM on its bench: floor, lights and named cameras framing the arm.
     Open it with:  python -m mujoco.viewer --mjcf=models/scene.xml -->
<mujoco model="srarm_scene">
  <include file="srarm.xml"/>

  <visual>
    <global offwidth="1920" offheight="1080" azimuth="90" elevation="-10"/>
    <quality shadowsize="2048" offsamples="4"/>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.45 0.45 0.45" specular="0.1 0.1 0.1"/>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.20 0.22 0.25" rgb2="0.28 0.30 0.33"
             width="512" height="512" mark="edge" markrgb="0.4 0.4 0.4"/>
    <material name="floor" texture="grid" texrepeat="8 8" reflectance="0.1"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.45 0.55 0.65" rgb2="0.1 0.12 0.15"
             width="256" height="256"/>
    <material name="stand" rgba="0.35 0.35 0.38 1"/>
  </asset>

  <worldbody>
    <light name="key" pos="-0.6 -1.2 1.6" dir="0.35 0.7 -0.8" diffuse="0.7 0.7 0.7" castshadow="true"/>
    <light name="fill" pos="0.8 -0.8 1.0" dir="-0.5 0.5 -0.5" diffuse="0.3 0.3 0.3" castshadow="false"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="floor" contype="0" conaffinity="0"/>
    <geom name="stand_post" type="box" size="0.03 0.03 0.27" pos="0 0.11 0.27" material="stand"
          contype="0" conaffinity="0"/>
    <geom name="stand_arm" type="box" size="0.03 0.03 0.03" pos="0 0.11 0.55" material="stand"
          contype="0" conaffinity="0"/>
    <camera name="front" pos="0 -1.25 0.45" xyaxes="1 0 0 0 0.1 1" fovy="45"/>
    <camera name="oblique" pos="-0.85 -0.95 0.8" xyaxes="0.75 -0.66 0 0.25 0.28 0.93" fovy="45"/>
    <camera name="close" pos="0 -0.75 0.45" xyaxes="1 0 0 0 0.1 1" fovy="45"/>
  </worldbody>
</mujoco>
