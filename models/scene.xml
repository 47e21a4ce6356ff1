<!-- The SR-ARM on its bench: floor, stand, lights and named cameras framing the arm.
     Open it with:  python -m mujoco.viewer --mjcf=models/scene.xml
     Tuned for offscreen rendering at video rate on a CPU (Mesa llvmpipe through EGL): a 1024 px
     shadow map for the one shadow-casting light (the floor casts none), no floor reflection (an
     extra pass), no multisampling here (it more than halves the frame rate on a CPU). The
     renderer (srarm_twin.render_scene) adds 4x multisampling on a GPU, and leaves the shadow
     pass out on a CPU unless asked (it costs about as much as the rest of the frame). -->
<mujoco model="srarm_scene">
  <include file="srarm.xml"/>

  <visual>
    <global offwidth="1920" offheight="1080" azimuth="90" elevation="-10"/>
    <quality shadowsize="1024" offsamples="0"/>
    <headlight ambient="0.30 0.30 0.32" diffuse="0.35 0.35 0.35" specular="0.05 0.05 0.05"/>
    <rgba haze="0.15 0.25 0.35 1"/>
  </visual>

  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.20 0.22 0.25" rgb2="0.27 0.29 0.32"
             width="256" height="256" mark="edge" markrgb="0.36 0.38 0.41"/>
    <material name="floor" texture="grid" texrepeat="25 25" reflectance="0"/>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.42 0.50 0.60" rgb2="0.10 0.12 0.15"
             width="128" height="128"/>
    <material name="stand" rgba="0.36 0.37 0.40 1" specular="0.2" shininess="0.2"/>
  </asset>

  <worldbody>
    <light name="key" pos="-0.55 -0.95 1.55" dir="0.4 0.7 -0.85" cutoff="38" exponent="2"
           diffuse="0.75 0.73 0.70" specular="0.3 0.3 0.3" castshadow="true"/>
    <light name="fill" pos="0.9 -0.7 0.9" dir="-0.7 0.55 -0.3" diffuse="0.25 0.27 0.30"
           specular="0 0 0" castshadow="false"/>
    <geom name="floor" type="plane" size="5 5 0.05" material="floor" contype="0" conaffinity="0" castshadow="false"/>
    <geom name="stand_foot" type="box" size="0.10 0.08 0.012" pos="0 0.11 0.012" material="stand"
          contype="0" conaffinity="0"/>
    <geom name="stand_post" type="box" size="0.025 0.025 0.27" pos="0 0.11 0.28" material="stand"
          contype="0" conaffinity="0"/>
    <geom name="stand_arm" type="box" size="0.03 0.03 0.03" pos="0 0.11 0.55" material="stand"
          contype="0" conaffinity="0"/>
    <!-- front and close look along +y at the hinge (x right, 8 degrees down); oblique from front left -->
    <camera name="front" pos="0 -0.8120 0.6641" xyaxes="1 0 0 0 0.1392 0.9903" fovy="45"/>
    <camera name="oblique" pos="-0.75 -0.85 0.9" xyaxes="0.7498 -0.6616 0 0.2580 0.2924 0.9208" fovy="45"/>
    <camera name="close" pos="0 -0.5942 0.6335" xyaxes="1 0 0 0 0.1392 0.9903" fovy="45"/>
  </worldbody>
</mujoco>
