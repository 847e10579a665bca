# pipeline parameters (ros2 run roadcalc_ros pipeline --ros-args --params-file config/pipeline.yaml):
# replay -> vehicle -> four inversions -> recorder in one process (what `roadcalc run` runs).
/**:
  ros__parameters:
    bag: ""                  # recorded drive to replay (rosbag2 directory). Required.
    output: ""               # output bag (wrench, state and profile topics). Required.
    window: 50               # samples per window [samples]. Default 50.
    rate: 1.0                # 1.0 real time, 0 burst (paced by the consumers). Default 1.0.
    vehicle: ref             # vehicle model (name or YAML path). Default ref.
    surrogate: ""            # tire-surrogate YAML; "" = shipped. Default "".
    start_offset: 0.0        # skip this much of the drive's start [s]. Default 0.
    duration: 0.0            # replay this much [s]; 0 = to the end. Default 0.
    overwrite: false         # replace an existing output bag. Default false.
    guide: auto              # what guides step 1 (vehicle_node's guide): auto = the drive's recorded
                             # sensors (ins > imu > wheels; the replay publishes them) or else its
                             # /truth; ins, imu, wheels, or truth. Default auto.
    # The recorder inside runs with its defaults (config/recorder_node.yaml), e.g. poll_period
    # 0.02 s: it takes the queued windows of its twelve streams every 20 ms (no wake-up per
    # window) and finalises the bag within about that long after the last final window.
