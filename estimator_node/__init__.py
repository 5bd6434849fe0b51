"""ROS 2 node package estimator_node (thin rclpy node; all math lives in blade_model)."""
