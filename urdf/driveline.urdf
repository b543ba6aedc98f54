<?xml version="1.0"?>
<!-- The driven wheels of driveline_node, for robot_state_publisher, RViz and Foxglove.

     Frames (REP-103: x forward, y left, z up):
       base_link                  centre of the front axle, at wheel-centre height
       wheel_front_left|right     wheel centres, NOT rotating: the frames of the wheel_torque/* wrenches
                                  (torque.y = hub torque about the axle, force.x = tyre longitudinal force)
       wheel_front_left|right_rotating   turn with the wheel hubs
     The continuous joints are named after the simulator's inertias J9L / J9R (wheel hubs),
     so robot_state_publisher takes their angles from the node's joint_states; the other
     joint_states entries (J1 ... J10R: engine to tyre belts) are not in this description.
     Half track 0.75 m is nominal (the simulation has no track width); wheel radius is the
     reference vehicle's loaded tyre radius 0.305 m, width 0.205 m (205/55 R16). -->
<robot name="ros_driveline">
  <link name="base_link"/>

  <link name="wheel_front_left"/>
  <joint name="wheel_front_left_mount" type="fixed">
    <parent link="base_link"/>
    <child link="wheel_front_left"/>
    <origin xyz="0 0.75 0" rpy="0 0 0"/>
  </joint>
  <link name="wheel_front_left_rotating">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.305" length="0.205"/></geometry>
    </visual>
  </link>
  <joint name="J9L" type="continuous">
    <parent link="wheel_front_left"/>
    <child link="wheel_front_left_rotating"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="wheel_front_right"/>
  <joint name="wheel_front_right_mount" type="fixed">
    <parent link="base_link"/>
    <child link="wheel_front_right"/>
    <origin xyz="0 -0.75 0" rpy="0 0 0"/>
  </joint>
  <link name="wheel_front_right_rotating">
    <visual>
      <origin xyz="0 0 0" rpy="1.5707963 0 0"/>
      <geometry><cylinder radius="0.305" length="0.205"/></geometry>
    </visual>
  </link>
  <joint name="J9R" type="continuous">
    <parent link="wheel_front_right"/>
    <child link="wheel_front_right_rotating"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
</robot>
