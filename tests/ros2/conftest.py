"""tests/ros2: the ROS 2 bridge. Its helper modules (ros_peer, netns_ros2)
are imported by name from this directory."""

import sys
from pathlib import Path

HERE = str(Path(__file__).resolve().parent)
if HERE not in sys.path:
    sys.path.insert(0, HERE)
