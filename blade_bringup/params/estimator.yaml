# Example parameters of the estimator node, node name estimator:
#   ros2 run estimator_node estimator --ros-args --params-file estimator.yaml
# (loop.launch.py passes this file). Every key is a declared parameter of the node:
# `ros2 param describe /estimator <name>` prints its description. The design parameters must
# match the plant's and the lqr's (see plant.yaml); the launch file sets mode, design_file,
# delay_steps, auth_key_file and use_sim_time.
estimator:
  ros__parameters:
    expected_subscribers: 1       # the lqr (recorder.yaml does not record modal_estimate)
    diagnostics_period: 1.0       # s between diagnostics messages
    burst_quiet: 2.0              # s without a rejected message that end a burst
    max_step_jump: 1000           # largest forward jump of the step index bridged as a gap
