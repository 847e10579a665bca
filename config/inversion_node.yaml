# inversion_node parameters (ros2 run roadcalc_ros inversion_node --ros-args --params-file
# config/inversion_node.yaml -r __node:=inversion_fl -p wheel:=fl); one node per wheel.
# Step 2 (paper eqs. 45-47): joins spindle/<wheel>/wrench_window and spindle/<wheel>/state_window,
# solves the index-2 control-constraint DAE of the tire surrogate (fixed-step Radau IIA, state kept
# between windows) and publishes road/<wheel>/profile_window (roadcalc_ros/msg/RoadProfileWindow).
# Statistics (samples, solve time per window, latency p50/p99) go to the log and to /diagnostics.
/**:
  ros__parameters:
    wheel: ""                # wheel of this node: fl, fr, rl or rr. Required.
    vehicle: ref             # vehicle of the shared two-step configuration (name or YAML path).
                             # Default ref.
    surrogate: ""            # tire-surrogate YAML (DESIGN.md "surrogate:" block, optional per-wheel
                             # overrides under "wheels:"); "" = the shipped config/surrogate.yaml.
    report_progress: true    # publish progress on replay/progress. Default true.
    latency_sensors: ""      # live latency statistics only: comma-separated guidance sensor topics
                             # slower than the wrench (e.g. chassis/odom,chassis/imu) whose arrival
                             # the 'ready' latency also counts; "" = the wrench windows only.
    poll_inputs: true        # take the wrench windows and latency_sensors messages when a state
                             # window arrives (they wake nobody; arrivals = their DDS reception
                             # stamps) instead of one callback each. Same profiles. Default true.
