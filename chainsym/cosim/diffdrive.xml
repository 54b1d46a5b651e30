<!-- chainsym cosim: the differential-drive robot of the paper, one body per robot.
     $name, $x, $y, $z, $yaw (rad -> deg given), $mass, $ixx, $iyy, $izz, $R, $L, $mw,
     $iw, $bx, $by, $bz, $rc, $cx, $cz, $comz filled per robot (chainsym/cosim/plant.py).
     The chassis' mass sits at the floor ($comz = -R below the axle): the ground force of a
     wheel torque then passes through it and the torques do not pitch the chassis (the
     planar model has no pitch); with it at the axle the chassis rocked onto a caster within
     0.16 s at 1.5 N m, lifting the wheels, which then spun freely. -->
<body name="$name" pos="$x $y $z" euler="0 0 $yaw_deg">
  <freejoint name="${name}_root"/>
  <inertial pos="0 0 $comz" mass="$mass" diaginertia="$ixx $iyy $izz"/>
  <geom name="${name}_chassis" type="box" size="$bx $by $bz" mass="0" contype="0"
        conaffinity="0" rgba="$rgba"/>
  <geom name="${name}_caster_f" type="sphere" size="$rc" pos="$cx 0 $cz" mass="0"
        friction="0 0 0" condim="1" priority="1" contype="1" conaffinity="0" rgba=".2 .2 .2 1"/>
  <geom name="${name}_caster_b" type="sphere" size="$rc" pos="-$cx 0 $cz" mass="0"
        friction="0 0 0" condim="1" priority="1" contype="1" conaffinity="0" rgba=".2 .2 .2 1"/>
  <body name="${name}_wheel_r" pos="0 -$L 0">
    <joint name="${name}_wheel_r" type="hinge" axis="0 1 0"/>
    <inertial pos="0 0 0" mass="$mw" diaginertia="$iw $iw $iw"/>
    <geom type="cylinder" size="$R $ww" euler="90 0 0" mass="0" contype="0"
          conaffinity="0" rgba=".1 .1 .1 1"/>
    <!-- the contact: a sphere of radius R rolls smoothly (a cylinder's rim contacts do not) -->
    <geom type="sphere" size="$R" mass="0" friction="$mu 0.005 0.0001" contype="1"
          conaffinity="0" rgba="0 0 0 0"/>
  </body>
  <body name="${name}_wheel_l" pos="0 $L 0">
    <joint name="${name}_wheel_l" type="hinge" axis="0 1 0"/>
    <inertial pos="0 0 0" mass="$mw" diaginertia="$iw $iw $iw"/>
    <geom type="cylinder" size="$R $ww" euler="90 0 0" mass="0" contype="0"
          conaffinity="0" rgba=".1 .1 .1 1"/>
    <!-- the contact: a sphere of radius R rolls smoothly (a cylinder's rim contacts do not) -->
    <geom type="sphere" size="$R" mass="0" friction="$mu 0.005 0.0001" contype="1"
          conaffinity="0" rgba="0 0 0 0"/>
  </body>
</body>
