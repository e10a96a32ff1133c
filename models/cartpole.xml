<!--
  Cart-pole of Qu, Yu, Low & Wierman (2020), Section 4.2, as a MuJoCo model.

  Parameters (the paper's): cart M = 0.5 kg, pole m = 0.2 kg, viscous cart friction
  b = 0.1 N s/m, pole inertia I = 0.006 kg m^2 about its centre of mass, pivot to centre
  of mass l = 0.3 m, g = 9.81 m/s^2, time step tau = 0.05 s.

  Sign convention (the paper's equations hold verbatim): phi = 0 is upright and the
  hinge axis is -y, so a positive phi moves the pole's centre of mass to
  (y - l sin phi, l cos phi).  Then the mass matrix is [[M+m, -m l cos phi],
  [-m l cos phi, I + m l^2]] exactly as printed in the paper.

  The input is a force F on the cart (motor on the slider, gear 1), unclamped: the
  paper's linear feedback u = -K x is applied as it is.  Geoms are visual only
  (contype = conaffinity = 0); the explicit <inertial> elements set the dynamics.
-->
<mujoco model="cartpole">
  <compiler angle="radian" inertiafromgeom="false"/>
  <option timestep="0.05" integrator="Euler" gravity="0 0 -9.81"/>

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
      <body name="pole" pos="0 0 0">
        <joint name="hinge" type="hinge" axis="0 -1 0"/>
        <inertial pos="0 0 0.3" mass="0.2" diaginertia="0.006 0.006 1e-4"/>
        <geom name="pole" type="capsule" fromto="0 0 0 0 0 0.6" size="0.015" rgba="0.9 0.5 0.1 1"/>
      </body>
    </body>
  </worldbody>

  <actuator>
    <motor name="force" joint="slider" gear="1"/>
  </actuator>
</mujoco>
