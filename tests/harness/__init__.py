"""Scenario harness of HEAD on ROS 2: ROS 2 message classes, a DDS client, process control.

Modules:
- :mod:`harness.interfaces` parses the project's ``.msg``/``.srv``/``.action`` files.
- :mod:`harness.msgs` generates Cyclone DDS classes from them (``types["geometry_msgs/msg/Pose"]``).
- :mod:`harness.dds` publishes, subscribes, waits and calls services over Cyclone DDS with the
  ROS 2 topic and service mapping; :mod:`harness.rclpy_backend` does the same with rclpy.
- :mod:`harness.procs` starts the project's executables and ``headctl launch``.
- :mod:`harness.netns` runs commands inside a private network namespace.
"""
