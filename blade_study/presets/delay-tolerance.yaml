study: delay-tolerance
description: >
  Loop delay d = 0-4 steps on the ATR at 72 rad/s, zeta_s 0.008: the design made for d
  (delay_steps: the commands in flight in its state) and the same design with 1 or 2 steps
  of delay more than it assumes (late commands it does not know of: extra_delay); the worst
  pole of the sampled loop, the loop's pole of each design mode, the node-6 RMS predicted
  and measured over a 10 s direct-call run.
blade: atr
compute: [stability, poles, predicted_rms, run]
axes:
  design.delay_steps: [0, 1, 2, 3, 4]
  extra_delay: [0, 1, 2]
fixed:
  zeta_s: 0.008
  seed: 1
  duration: 10.0
noise: {disturbance_std: 0.01, directions: [1, 2, 3], command_std: 10.0, sensor_std: 0.001}
