<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>vbi_ros</name>
  <version>0.1.0</version>
  <description>Streaming on-vehicle bridge detection from two axle accelerometers (vehicle-bridge interaction), with a VBI simulator, a live ROS 2 detector node, rosbag2 MCAP replay and fleet batch tools.</description>
  <maintainer email="vbi-ros@example.com">vbi_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- ROS 2 (Jazzy) packages -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- the typed event (optional at run time: without it bridge_events stays JSON only) -->
  <exec_depend>vbi_ros_interfaces</exec_depend>

  <!-- Python libraries with rosdep keys -->
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Python libraries without a rosdep key: install them with pip beside a native ROS install,
       exactly as setup.py's install_requires pins them (README "Install"):
         pip install 'rosbags>=0.11.9,<0.12' 'mcap>=1.1'
       and for the fleet tools: pip install 'dask[distributed]>=2024.1' 'pyarrow>=14' 'pandas>=2.0' 'paho-mqtt>=2.0' -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>
