study: faults
description: >
  Faults in the plant of the ATR's zeta_s 0.008 design at 72 rad/s. From 5 s on in a 20 s
  direct-call run (blade_loop.faults, the loop is not told): none, the four AFCs of station
  2 dead or stuck, its four sensors dead, station 1 and 2 actuators dead, the controller
  off, the actuators at half and a quarter of their authority; two seeds each. Per case
  the node-6 RMS over the run and from the onset on (fault_rms), against the unfaulted
  loop's prediction, the clamps, limits and the stability monitor's trip.
blade: atr
compute: [stability, predicted_rms, run]
axes:
  faults: [none, "actuator:dead:4-7@5", "actuator:stuck:4-7@5", "sensor:dead:4-7@5",
           "actuator:dead:0-7@5", "controller:off@5", "gain:0.5@5", "gain:0.25@5"]
  seed: [1, 2]
fixed:
  zeta_s: 0.008
  duration: 20.0
# the analysis tests' disturbance: white w 0.01 on f2, f3, m1 of every element, 10 V/s
# command noise, 1 mV sensor noise
noise: {disturbance_std: 0.01, directions: [1, 2, 3], command_std: 10.0, sensor_std: 0.001}
