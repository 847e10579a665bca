# recorder_node parameters (ros2 run roadcalc_ros recorder_node --ros-args --params-file config/recorder_node.yaml)
# Subscribes to window streams and writes one message per sample to a rosbag2 (MCAP) bag.
recorder_node:
  ros__parameters:
    output: ""               # output bag directory. Required.
    topics:                  # window topics to record; the name's ending picks the type and the
                             # bag topic: *wrench_window -> /spindle/<w>/wrench (WrenchStamped),
                             # *state_window -> /spindle/<w>/state, *profile_window -> /road/<w>/profile.
                             # Default: the four spindle/<w>/wrench_window topics.
      - spindle/fl/wrench_window
      - spindle/fr/wrench_window
      - spindle/rl/wrench_window
      - spindle/rr/wrench_window
    overwrite: false         # replace an existing output bag. Default false.
    exit_on_final: true      # finalise the bag and exit once every stream delivered its final
                             # window. Default true. (SIGINT/SIGTERM always finalise; the bag is
                             # then marked partial in metadata.yaml custom_data.)
    stall_timeout: 30.0      # [s] after the first window: no window for this long (a publisher
                             # died) -> finalise the bag, marked partial, and exit 1. 0 = wait
                             # forever. Default 30. A vanished publisher is logged at once.
    poll_period: 0.02        # [s] the queued windows of all streams are taken this often (a window
                             # wakes nobody: ~40-50 us of CPU saved per window, ~1200 windows/s at
                             # window 10); the bag is finalised within about this long after the
                             # last final window. 0.0 = a callback per window. Default 0.02.
