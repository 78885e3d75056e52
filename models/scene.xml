<!-- ipmj scene: the cart-pole of cartpole.xml with a floor, lights and a backdrop for
     offscreen rendering. Nothing here changes the dynamics (every geom is visual). -->
<mujoco model="ipmj_cartpole_scene">
  <include file="cartpole.xml"/>

  <visual>
    <headlight ambient="0.4 0.4 0.4" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <global offwidth="1280" offheight="720"/>
    <quality shadowsize="0"/>
  </visual>

  <asset>
    <texture name="sky" type="skybox" builtin="gradient" rgb1="0.75 0.85 0.95" rgb2="1 1 1" width="256" height="256"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.92 0.92 0.92" rgb2="0.80 0.80 0.80" width="256" height="256"/>
    <material name="floor_paint" texture="grid" texrepeat="8 8" reflectance="0"/>
  </asset>

  <worldbody>
    <light name="key_light" pos="0 -2 3" dir="0 0.6 -1" directional="true" castshadow="false"/>
    <geom name="floor" class="visual" type="plane" size="6 3 0.1" pos="0 0 -0.5" material="floor_paint"/>
    <camera name="overview" pos="0 -3 0.3" xyaxes="1 0 0 0 0 1"/>
  </worldbody>
</mujoco>
