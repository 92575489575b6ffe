"""ROS 2 over DDS without a ROS install: `slipd ros2-bridge` (slipd.ros2.bridge),
message types generated from rosbags' definitions (slipd.ros2.types), ROS 2's
names and QoS (slipd.ros2.wire), rosbag2 recordings (slipd.ros2.rosbag).
Needs the optional extra: pip install 'slipd[ros2]'."""
