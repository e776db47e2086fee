"""The ROS shell: the torque_node and the live bag player (the only modules that import rclpy)."""
