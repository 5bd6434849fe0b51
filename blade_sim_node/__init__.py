"""ROS 2 node package blade_sim_node (thin rclpy node; all math lives in blade_model)."""
