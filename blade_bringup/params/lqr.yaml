# Example parameters of the LQR node, node name lqr:
#   ros2 run lqr_node lqr --ros-args --params-file lqr.yaml
# (loop.launch.py passes this file). Every key is a declared parameter of the node:
# `ros2 param describe /lqr <name>` prints its description. The design parameters must match
# the plant's and the estimator's (see plant.yaml); the launch file sets mode, design_file,
# delay_steps, auth_key_file, use_sim_time, expected_subscribers and topology (from its
# topology argument).
lqr:
  ros__parameters:
    topology: three-node          # three-node: the estimator node; fused: fused controller
    rate_limit: 1000000.0         # V/s, largest commanded voltage rate
    estimate_timeout: 5.0         # lockstep: s to wait for an estimate (then DEGRADED; default 2)
    watchdog_periods: 5           # periods without an estimate that trip the watchdog
    watchdog_hold_periods: 50     # periods the watchdog holds ua before the decay
    watchdog_decay_rate: 500.0    # V/s, the watchdog's ramp of ua to 0 V
    monitor_window: 100           # stability monitor: steps per window
    monitor_ratio: 6.0            # trip above this multiple of the reference energy
    monitor_hold: 3               # consecutive windows over the ratio that trip it
    dither_amplitude: 0.0         # V RMS per actuator added to the commands (0: off)
    dither_f_lo: 0.0              # Hz, dither band start
    dither_f_hi: 0.0              # Hz, dither band end (0: Nyquist)
    dither_tilt: 0.0              # line amplitudes fall as (f / f_lo)^-tilt
    dither_seed: 0                # seed of the dither's random phases
