study: rotor-speed-robustness
description: >
  The 72 rad/s design of the ATR closed around the plant at 0.85 to 1.1 times the nominal
  rotor speed, at zeta_s 0 and 0.008 (each with its own design at that zeta_s, made at
  72 rad/s). Per case the worst pole of the sampled loop (stable or not, growth rate), the
  loop's pole of each design mode, the node-6 RMS predicted and measured over a 10 s
  direct-call run.
blade: atr
compute: [stability, poles, predicted_rms, run]
axes:
  zeta_s: [0.0, 0.008]
  speed_ratio: [0.85, 0.8625, 0.875, 0.8875, 0.9, 0.9125, 0.925, 0.9375, 0.95, 0.9625,
                0.975, 0.9875, 1.0, 1.0125, 1.025, 1.0375, 1.05, 1.0625, 1.075, 1.0875, 1.1]
fixed:
  seed: 1
  duration: 10.0
# the analysis tests' disturbance: white w 0.01 on f2, f3, m1 of every element, 10 V/s
# command noise, 1 mV sensor noise (the loop stays linear: no voltage clamps)
noise: {disturbance_std: 0.01, directions: [1, 2, 3], command_std: 10.0, sensor_std: 0.001}
