study: identification-mc
description: >
  Monte-Carlo of the modal identification on the ATR's zeta_s 0.008 design: 20 seeds
  (1000-1019) x 60 s of the closed direct-call loop, each seed ambient (output-only and the
  disturbance-based IO check) and with the dither 350@8-320/0.4 (IO from the recorded
  dither); per design mode the identified f and zeta with their jackknife sigma against the
  loop's own pole (bias, RMS error, 2-sigma coverage over the seeds). What
  bench/bench_identification_mc.py prints.
blade: atr
compute: [identification]
axes:
  seed: [1000, 1001, 1002, 1003, 1004, 1005, 1006, 1007, 1008, 1009,
         1010, 1011, 1012, 1013, 1014, 1015, 1016, 1017, 1018, 1019]
  dither: [none, 350@8-320/0.4]
fixed:
  duration: 60.0
  zeta_s: 0.008
# the analysis tests' disturbance: white w 0.01 on f2, f3, m1 of every element, 10 V/s
# command noise, 1 mV sensor noise (keeps ua well inside +-1500 V)
noise: {disturbance_std: 0.01, directions: [1, 2, 3], command_std: 10.0, sensor_std: 0.001}
identification:
  methods: [dither, output-only, io]
