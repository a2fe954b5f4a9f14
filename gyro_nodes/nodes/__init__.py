"""ROS 2 nodes: thin rclpy shells around :mod:`gyro_nodes.core`."""
