<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>formation_ros</name>
  <version>0.1.0</version>
  <description>Decentralised formation control of unicycle robots around a target with
    obstacle avoidance (El Kamel, Beji, Abichou, SyRoCo 2009): one agent node per robot,
    a kinematic unicycle simulator, MCAP recording, replay and scoring.</description>
  <maintainer email="maintainers@formation-ros.invalid">formation_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- Every key resolves with rosdep on Jazzy: ROS packages of the jazzy distribution,
       the others in rosdistro's rosdep/python.yaml (test/test_package.py keeps the list). -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- launch/formation.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip: mcap-ros2-support, which brings mcap (with zstandard and lz4) -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- formation-ros plot -->
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Pillow: formation-ros animate writes GIFs with it (matplotlib needs it too) -->
  <exec_depend>python3-pil</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <!-- property-based fuzzing of scenarios, messages and recordings -->
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>domain_coordinator</test_depend>
  <!-- pip: rosbags, an independent reader of the recordings -->
  <test_depend>python3-rosbags-pip</test_depend>
  <!-- the test that builds the package with colcon and resolves it in the ament index -->
  <test_depend>python3-colcon-common-extensions</test_depend>
  <test_depend>ament_index_python</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
