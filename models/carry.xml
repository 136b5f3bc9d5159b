<!--
  coopcarry cooperative-carry scene, version 1.
  One-degree-of-freedom linear motor (the robot) and a simulated human arm carrying an object along
  world x.  Sign convention: +x points from the robot towards the human, so a pull is a +x movement.
  Every number is sourced or marked illustrative in models/README.md.  Names used by code are a
  public contract (docs/design.md, section 7): rail, carriage, motor, handle, ft_site, ft_force, ft_torque,
  hand, arm, grip.
-->
<mujoco model="coopcarry_carry">
  <compiler angle="radian" autolimits="true"/>
  <!-- 1 ms physics step = the paper's 1 ms control period; implicitfast keeps the stiff servo stable.
       Sparse Jacobians and no solver warm start make a carry step bit-identically whether it is
       alone in its model or one of many independent copies in one model (batched sweeps): with a
       warm start the solver picks its start for the whole model at once, and dense Jacobian rows
       sum over every copy's dofs. The grip's soft equality needs one Newton iteration either way. -->
  <option timestep="0.001" integrator="implicitfast" gravity="0 0 -9.81" jacobian="sparse">
    <flag warmstart="disable"/>
  </option>

  <default>
    <default class="coopcarry">
      <geom contype="0" conaffinity="0"/>
      <default class="visual">
        <geom group="2" density="0"/>
      </default>
    </default>
  </default>

  <worldbody>
    <light pos="0 -1 2" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.9 0.9 0.9 1" contype="0" conaffinity="0"/>
    <!-- Rail: visual only; travel is limited by the joint range below. -->
    <geom name="rail_geom" class="visual" type="box" pos="0 0 0.38" size="0.45 0.03 0.01"
          rgba="0.4 0.4 0.45 1"/>

    <body name="carriage" pos="0 0 0.4" childclass="coopcarry">
      <!-- Travel +-0.4 m [I]: room for the paper's largest 0.19 m movement either way. -->
      <joint name="rail" type="slide" axis="1 0 0" range="-0.4 0.4" damping="0"/>
      <!-- Linear-motor carriage 5 kg [I]. -->
      <geom name="carriage_geom" type="box" size="0.06 0.05 0.02" mass="5.0" rgba="0.2 0.3 0.6 1"/>

      <!-- Carried object: rigid on the carriage, beside (not above) the sensor so the F/T sensor
           measures only the handle. Its mass is set from the scenario (scene.object_mass_kg). -->
      <body name="object" pos="0 0.12 0.04">
        <geom name="object_geom" type="box" size="0.08 0.06 0.04" mass="2.0" rgba="0.8 0.6 0.3 1"/>
      </body>

      <!-- Handle: rigid on the carriage through the 6-axis F/T sensor at the interface. -->
      <body name="handle" pos="0 0 0.02">
        <site name="ft_site" pos="0 0 0" size="0.012" rgba="1 0 0 1"/>
        <!-- 0.3 kg handle [I], centre of mass 0.1 m above the sensor. -->
        <geom name="handle_geom" type="capsule" fromto="0 0 0.01 0 0 0.19" size="0.015" mass="0.3"
              rgba="0.2 0.2 0.2 1"/>
        <site name="grip_site" pos="0 0 0.15" size="0.01" rgba="0 1 0 1"/>
      </body>
    </body>

    <!-- Human: hand body carrying the arm's effective mass on its own slide joint along x.
         Its muscles are modelled in Python and act through the motor actuator "muscle". -->
    <body name="hand" pos="0 0 0.57" childclass="coopcarry">
      <joint name="arm" type="slide" axis="1 0 0" range="-0.6 0.6"/>
      <!-- Effective hand mass, always overwritten from the subject (human.subject): 1.5 kg
           here is a placeholder [I]; [L 0.5-1.0] for the forearm turning about the elbow
           (docs/humans.md). -->
      <geom name="hand_geom" type="sphere" size="0.035" mass="1.5" rgba="0.9 0.7 0.6 1"/>
      <!-- Palm/skin compliance between the arm and the handle, in physical units (N/m, N s/m),
           overwritten from the scenario (scene.grip_*). -->
      <body name="palm" pos="0 0 0">
        <joint name="grip" type="slide" axis="1 0 0" stiffness="10000" damping="97"/>
        <geom name="palm_geom" type="box" size="0.01 0.03 0.02" mass="0.05" rgba="0.9 0.6 0.5 1"/>
      </body>
    </body>
  </worldbody>

  <equality>
    <!-- Grip: the palm is held to the handle at the grip point. anchor is in palm coordinates
         (its origin = grip_site), so the grip force acts 0.15 m above the sensor and gives a
         physical torque reading. -->
    <connect name="grip_attach" body1="palm" body2="handle" anchor="0 0 0" solref="0.002 1"
             solimp="0.99 0.99 0.001 0.5 2"/>
  </equality>

  <actuator>
    <!-- Stiff position servo with position and velocity set-points (two ctrl slots:
         [x_des, v_des]); force limit +-300 N [I]. -->
    <pid name="motor" joint="rail" kp="200000" kv="3000" input="pos vel" forcerange="-300 300"/>
    <!-- The human's net muscle force on the hand [N], computed in Python. -->
    <motor name="muscle" joint="arm" gear="1" ctrlrange="-200 200"/>
  </actuator>

  <sensor>
    <force name="ft_force" site="ft_site"/>
    <torque name="ft_torque" site="ft_site"/>
    <framepos name="grip_pos" objtype="site" objname="grip_site"/>
  </sensor>

  <keyframe>
    <key name="home" qpos="0 0 0" ctrl="0 0 0"/>
  </keyframe>
</mujoco>
