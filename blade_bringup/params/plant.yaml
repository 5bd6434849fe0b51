# Example parameters of the plant node, node name blade_sim:
#   ros2 run blade_sim_node blade_sim --ros-args --params-file plant.yaml
# (loop.launch.py passes this file). Every key is a declared parameter of the node:
# `ros2 param describe /blade_sim <name>` prints its description.
# The design parameters (design_file, blade, modes, rate_hz, structural_damping, delay_steps,
# omega) must be the same for the plant, the estimator and the lqr; this example leaves them
# at their defaults. The launch file sets mode, design_file, delay_steps, auth_key_file and the
# subscriber counts (expected_subscribers, expected_recorders); floats need their decimal point.
blade_sim:
  ros__parameters:
    duration: 10.0                # simulated seconds, then the plant stops (and the launch)
    seed: 1                       # noise seed
    plant: linear                 # linear | reduced | nonlinear
    disturbance_std: 0.01         # N, N m per sample and component
    disturbance_directions: [f2, f3, m1]
    command_noise_std: 10.0       # V/s added to the applied voltage rate
    sensor_noise_std: -1.0        # V; -1: the blade file's
    state_nodes: [6]              # FE nodes published on plant_state
    rms_node: 6                   # FE node of the reported RMS (the paper's node 6)
    start_delay: 1.0              # s after the peers matched (the recorder needs a moment)
    step_timeout: 10.0            # lockstep: s without a command before the plant gives up
    slew_limit: 1000000.0         # V/s, the actuator amplifiers' slew limit
    diagnostics_period: 1.0       # s between diagnostics messages
    # the lqr's dither (lqr.yaml), only for the predicted node RMS: set the same values there
    dither_amplitude: 0.0         # V RMS per actuator (0: no dither in the prediction)
    dither_f_lo: 0.0              # Hz, dither band start
    dither_f_hi: 0.0              # Hz, dither band end (0: Nyquist)
    dither_tilt: 0.0              # line amplitudes fall as (f / f_lo)^-tilt
    dither_seed: 0                # seed of the dither's random phases
