"""ROS 2 over Zenoh without ROS installed: the rmw_zenoh layout, a fake TurtleBot3 and the bridge's ROS side.

- :mod:`.rmw`: rmw_zenoh's key expressions, type hashes, attachment and liveliness tokens (pure).
- :mod:`.node`: a ROS 2 "context" and its nodes over one Zenoh session (tokens, attachments).
- :mod:`.session`: opening the Zenoh session these use.
- :mod:`.fake_robot`: a ROS-free TurtleBot3 Burger speaking the ROS 2 side (``formation ros2-fake-robot``).
- :mod:`.bridge_ros_side`: the bridge's ROS-side half (its own CDR codec, frames, ``Ros2RobotLink``).
"""
