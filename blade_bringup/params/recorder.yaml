# Example parameters of the recorder, node name blade_recorder:
#   ros2 run blade_recorder record --ros-args --params-file recorder.yaml
# (loop.launch.py passes this file). Every key is a declared parameter of the node:
# `ros2 param describe /blade_recorder <name>` prints its description. The launch file sets
# mode, use_sim_time, output and overwrite.
blade_recorder:
  ros__parameters:
    output: loop                  # the bag folder (loop/metadata.yaml + loop/loop_0.mcap; NAME.mcap: one file)
    overwrite: false              # replace an existing output file
    # every topic of the loop but modal_estimate (a function of what is recorded, as
    # `blade loop --record` does); dither has messages only when the LQR's dither is on
    topics: [sensor_voltages, disturbance, actuator_command, dither, plant_state, /diagnostics,
             /clock]
    compression: zstd             # none | zstd | lz4
    chunk_size: 786432            # uncompressed bytes that close a chunk
    flush_period: 0.25            # s; a SIGKILL loses at most this much of the recording
    node_parameters: true         # store the other nodes' parameters at the end
    metadata: [source=blade_bringup/params/recorder.yaml]
