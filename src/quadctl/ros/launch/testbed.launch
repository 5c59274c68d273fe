<!-- The 3-DOF testbed as a ROS graph: testbed (simulated gimbal), controller, ground station and a bag recorder.

     ROS_PACKAGE_PATH=$(python -c 'import quadctl.ros, os; print(os.path.dirname(quadctl.ros.__file__))') \
         roslaunch quadctl testbed.launch controller:=adsc realtime:=false duration:=10

     `quadctl ros testbed` starts the same graph (and a roscore on a free port) without roslaunch; docs/ros.md. -->
<launch>
  <arg name="scenario" default="paper-testbed"/>
  <arg name="controller" default="adsc"/>
  <arg name="realtime" default="false"/>
  <arg name="duration" default="10.0"/>
  <arg name="rate" default="100.0"/>
  <arg name="record" default="true"/>
  <arg name="bag" default="quadctl-testbed.bag"/>

  <!-- lock-step: the testbed publishes /clock and every node runs on it -->
  <param name="/use_sim_time" value="$(eval not realtime)"/>
  <group ns="quadctl">
    <param name="scenario" value="$(arg scenario)"/>
    <param name="controller" value="$(arg controller)"/>
    <param name="realtime" value="$(arg realtime)"/>
    <param name="duration" value="$(arg duration)"/>
    <param name="rate" value="$(arg rate)"/>
    <param name="record" value="$(arg record)"/>
  </group>

  <!-- the ground station and the recorder are niced: off the control loop's path (quadctl.ros.graph.NICE) -->
  <node pkg="quadctl" type="quadctl_node" name="ground_station" args="ground_station" output="screen"
        launch-prefix="nice -n 10"/>
  <node pkg="quadctl" type="quadctl_node" name="controller" args="controller" output="screen"/>
  <!-- the run ends when the testbed has flown the duration -->
  <node pkg="quadctl" type="quadctl_node" name="testbed" args="testbed" output="screen" required="true"/>
  <!-- the topics of quadctl.ros.msgs.recorded() for both shipped testbed scenarios (paper-testbed: /imu0, /imu1;
       paper-testbed-noisy-truth: /imu); a suite with more IMUs adds /imuN/data and /imuN/mag -->
  <node if="$(arg record)" pkg="rosbag" type="record" name="recorder" output="screen" launch-prefix="nice -n 19"
        args="--lz4 -O $(arg bag) /imu0/data /imu0/mag /imu1/data /imu1/mag /imu/data /imu/mag
              /joint_states /testbed/truth /testbed/info /motor_command /controller/attitude_setpoint
              /controller/internals /controller/info /ground_station/attitude_command /ground_station/info"/>
</launch>
