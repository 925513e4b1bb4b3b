<!-- A cart on a straight rail, pushed by a force motor and watched by sensors.
     MuJoCo 4 ignores the sensors' noise attribute (readings come back exact):
     noisy measurements come from sim.sensors. The beacon site stands off the rail
     for the range sensor. SI units: metres, kilograms, seconds, newtons. -->
<mujoco model="cart">
  <option timestep="0.01" integrator="implicitfast"/>
  <visual><global offwidth="640" offheight="480"/></visual>
  <worldbody>
    <light pos="0 -1 3" dir="0 0.3 -1"/>
    <geom name="floor" type="plane" size="3 2 0.05" rgba="0.85 0.85 0.8 1" contype="0" conaffinity="0"/>
    <geom name="rail" type="box" size="2.2 0.02 0.02" pos="0 0 0.05" rgba="0.3 0.3 0.3 1" contype="0" conaffinity="0"/>
    <geom name="stop_left" type="box" size="0.02 0.08 0.08" pos="-2.17 0 0.12" rgba="0.6 0.1 0.1 1" contype="0" conaffinity="0"/>
    <geom name="stop_right" type="box" size="0.02 0.08 0.08" pos="2.17 0 0.12" rgba="0.6 0.1 0.1 1" contype="0" conaffinity="0"/>
    <site name="beacon" type="cylinder" pos="0.2 0.3 0.25" size="0.05 0.25" rgba="0.1 0.4 0.9 1"/>
    <camera name="side" pos="0 -4.5 1.6" xyaxes="1 0 0 0 0.34 1"/>
    <body name="cart" pos="0 0 0.12">
      <!-- end stops: the joint range; damping: viscous rail friction (N s/m) -->
      <joint name="slider" type="slide" axis="1 0 0" limited="true" range="-2 2" damping="1.0"/>
      <geom name="body" type="box" size="0.15 0.1 0.05" mass="2.0" rgba="0.9 0.5 0.1 1"/>
      <site name="cart_site" pos="0 0 0.06"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="motor" joint="slider" gear="1" ctrllimited="true" ctrlrange="-10 10"/>
  </actuator>
  <sensor>
    <jointpos name="position" joint="slider" noise="0.05"/>
    <jointvel name="velocity" joint="slider" noise="0.05"/>
  </sensor>
</mujoco>
