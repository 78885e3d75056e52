<!--
  ipmj cart-pole: the plant of Table I of Isa, Hamza & Muhammad, "Hybrid Fuzzy Control of
  Nonlinear Inverted Pendulum System".

  Units: SI throughout (m, kg, s, N, rad). Conventions (docs/design.md):
    - slide joint "cart_slide" along +x: generalised coordinate x, m;
    - hinge "pole_hinge" about +y: generalised coordinate theta, rad; theta = 0 is the
      pendulum upright, positive theta tilts the bob towards +x, bob at (x + l sin theta, l cos theta);
    - motor "cart_force" on the slide, gear 1: the control is the force on the cart, N.
  No friction, damping, armature, force limit or contacts (the paper has none): every geom is
  visual. ipmj.plant edits masses, length, gravity and the plant options (joint damping, the
  cart's frictionloss, the motor's ctrlrange) in place; this file holds Table I's values.
-->
<mujoco model="ipmj_cartpole">
  <compiler angle="radian" inertiafromgeom="false" autolimits="true"/>

  <!-- 1 ms step: the paper's controllers run at 1 kHz, one step per tick. RK4 because it is
       4th-order accurate on these smooth, contact-free dynamics: 5 s trajectories match a tight
       ODE solution of the Lagrange model to ~1e-9, where MuJoCo's semi-implicit Euler is only
       first order (~1e-3). Contacts are off: the model has nothing that touches. -->
  <option timestep="0.001" integrator="RK4" gravity="0 0 -9.8">
    <flag contact="disable"/>
  </option>

  <default>
    <default class="visual">
      <geom contype="0" conaffinity="0" group="1" density="0"/>
    </default>
    <joint damping="0" armature="0" frictionloss="0" limited="false"/>
  </default>

  <asset>
    <material name="cart_paint" rgba="0.20 0.40 0.80 1"/>
    <material name="rod_paint" rgba="0.85 0.55 0.15 1"/>
    <material name="bob_paint" rgba="0.80 0.15 0.15 1"/>
    <material name="rail_paint" rgba="0.45 0.45 0.45 1"/>
  </asset>

  <worldbody>
    <!-- Track, visual only: 4 m long. -->
    <geom name="rail" class="visual" type="box" size="2 0.01 0.01" pos="0 0 -0.06" material="rail_paint"/>

    <body name="cart" pos="0 0 0">
      <joint name="cart_slide" type="slide" axis="1 0 0"/>
      <!-- Table I: M = 1.2 kg. The cart only translates, so its inertia never enters the
           dynamics; it is only required to be positive. -->
      <inertial pos="0 0 0" mass="1.2" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="cart_body" class="visual" type="box" size="0.08 0.05 0.04" material="cart_paint"/>
      <!-- Follows the cart's centre of mass, looking along +y. -->
      <camera name="follow" mode="trackcom" pos="0 -1.6 0.25" xyaxes="1 0 0 0 0 1"/>

      <body name="pole" pos="0 0 0">
        <joint name="pole_hinge" type="hinge" axis="0 1 0"/>
        <!-- Table I: m = 0.2 kg point bob at l = 0.36 m on a massless rod. The bob's own
             inertia, 1e-9 kg m^2 (MuJoCo needs it > 0), is ipmj.params.BOB_INERTIA and is
             carried by the analytic model too. -->
        <inertial pos="0 0 0.36" mass="0.2" diaginertia="1e-9 1e-9 1e-9"/>
        <!-- Rod: capsule centred at l/2 with half-length l/2 (pos/size, not fromto, so that
             ipmj.plant can edit the length in place). -->
        <geom name="rod" class="visual" type="capsule" pos="0 0 0.18" size="0.008 0.18" material="rod_paint"/>
        <geom name="bob" class="visual" type="sphere" pos="0 0 0.36" size="0.025" material="bob_paint"/>
        <site name="bob_site" pos="0 0 0.36" size="0.005"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <!-- Force on the cart, N; unbounded (the paper gives no limit). CartPoleParams.force_limit
         F adds ctrllimited="true" ctrlrange="-F F": MuJoCo then clips the control itself. -->
    <motor name="cart_force" joint="cart_slide" gear="1"/>
  </actuator>

  <keyframe>
    <!-- qpos = [x (m), theta (rad)] -->
    <key name="upright" qpos="0 0" qvel="0 0"/>
    <key name="hanging" qpos="0 3.141592653589793" qvel="0 0"/>
  </keyframe>
</mujoco>
