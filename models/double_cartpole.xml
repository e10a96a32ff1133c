<!--
  Double inverted pendulum on a cart (hybridpg_mj's own model, plant "double-cartpole").

  State x = [y, phi1, phi2, y_dot, phi1_dot, phi2_dot] (joints slider, hinge1, hinge2):
  y the cart position (m), phi1 the lower pole's angle from upright, phi2 the upper pole's
  angle relative to the lower pole (rad).  phi = 0 is upright; both hinge axes are -y, as
  in models/cartpole.xml (a positive angle tips the pole towards -x).

  Parameters (SI units):
    cart:       M  = 0.5 kg, viscous friction b = 0.1 N s/m (damping on the slider)
    lower pole: m1 = 0.2 kg, length L1 = 0.6 m, centre of mass l1 = 0.3 m from the
                pivot, inertia I1 = 0.006 kg m^2 about its centre of mass
                (the paper's single pole)
    upper pole: m2 = 0.1 kg, length L2 = 0.3 m, centre of mass l2 = 0.15 m from its
                pivot at the lower pole's tip, inertia I2 = m2 L2^2 / 12 = 7.5e-4 kg m^2
    hinges:     viscous friction 1e-3 N m s/rad each
    g = 9.81 m/s^2; physics time step 0.01 s, semi-implicit Euler; the task card steps
    it 5 times per control step (frame_skip 5: control at tau = 0.05 s, zero-order hold).

  The input is a force on the cart (motor "force", gear 1, unclamped).  Geoms are visual
  only (contype = conaffinity = 0); the explicit <inertial> elements set the dynamics.
-->
<mujoco model="double_cartpole">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.01" integrator="Euler" gravity="0 0 -9.81"/>

  <default>
    <geom contype="0" conaffinity="0"/>
  </default>

  <worldbody>
    <light pos="0 0 4" dir="0 0 -1"/>
    <geom name="rail" type="capsule" fromto="-5 0 0 5 0 0" size="0.01" rgba="0.5 0.5 0.5 1"/>
    <body name="cart" pos="0 0 0">
      <joint name="slider" type="slide" axis="1 0 0" damping="0.1"/>
      <inertial pos="0 0 0" mass="0.5" diaginertia="1e-3 1e-3 1e-3"/>
      <geom name="cart" type="box" size="0.1 0.05 0.04" rgba="0.2 0.4 0.8 1"/>
      <body name="pole1" pos="0 0 0">
        <joint name="hinge1" type="hinge" axis="0 -1 0" damping="1e-3"/>
        <inertial pos="0 0 0.3" mass="0.2" diaginertia="0.006 0.006 1e-4"/>
        <geom name="pole1" type="capsule" fromto="0 0 0 0 0 0.6" size="0.015"
              rgba="0.9 0.5 0.1 1"/>
        <body name="pole2" pos="0 0 0.6">
          <joint name="hinge2" type="hinge" axis="0 -1 0" damping="1e-3"/>
          <inertial pos="0 0 0.15" mass="0.1" diaginertia="7.5e-4 7.5e-4 1e-5"/>
          <geom name="pole2" type="capsule" fromto="0 0 0 0 0 0.3" size="0.012"
                rgba="0.8 0.2 0.2 1"/>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="force" joint="slider" gear="1"/>
  </actuator>
</mujoco>
