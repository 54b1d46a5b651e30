<mujoco model="chainsym-$spec">
  <!-- chainsym cosim: the fleet of spec '$spec' on a plane of friction $mu -->
  <option timestep="$timestep" gravity="0 0 -9.81" integrator="implicitfast" cone="elliptic"
          impratio="10"/>
  <default><geom solref="$solref 1"/></default>
  <visual><global offwidth="960" offheight="720"/></visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1=".85 .85 .85" rgb2=".75 .75 .75"
             width="256" height="256"/>
    <material name="grid" texture="grid" texrepeat="8 8"/>
  </asset>
  <worldbody>
    <light pos="0 0 6" dir="0 0 -1" directional="true"/>
    <geom name="ground" type="plane" size="$half $half 0.1" material="grid"
          friction="$mu 0.005 0.0001" contype="0" conaffinity="1"/>
$robots
  </worldbody>
  <actuator>
$actuators
  </actuator>
</mujoco>
