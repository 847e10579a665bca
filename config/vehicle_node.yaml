# vehicle_node parameters (ros2 run roadcalc_ros vehicle_node --ros-args --params-file config/vehicle_node.yaml)
# Step 1 (paper eq. 36): subscribes to spindle/<wheel>/wrench_window (4 wheels), integrates system A
# force-excited by those loads (RK4 at the sample period, drift guidance) and publishes the spindle
# motion on spindle/<wheel>/state_window (roadcalc_ros/msg/SpindleStateWindow). Guided by a sensor
# set-up it also subscribes to chassis/odom, chassis/imu and spindle/joint_states and gives the same
# spindle motion as `roadcalc invert --guide <set-up>` of the drive (to rounding, any window size).
vehicle_node:
  ros__parameters:
    vehicle: ref             # vehicle model: a name from config/vehicles (ref, var1, var2, var3) or a
                             # YAML path. Default ref.
    surrogate: ""            # tire-surrogate YAML of the shared two-step configuration; "" = the
                             # shipped config/surrogate.yaml. Default "".
    reference_bag: ""        # the drive as a bag: with guide truth its /truth chassis motion guides
                             # step 1 (drift guidance and initial state); with a sensor set-up its
                             # recorded sensors give the driver's target speed (offline fit) while
                             # the live sensor topics guide. "" = none. Default "".
    guide: auto              # what guides step 1: auto = with reference_bag its sensors (ins > imu >
                             # wheels) or else its /truth, without reference_bag the live sensor
                             # topics that have publishers (none: unguided, needs target_speed);
                             # ins = chassis/odom + chassis/imu + spindle/joint_states, imu =
                             # chassis/imu + spindle/joint_states, wheels = spindle/joint_states
                             # (nav_msgs/Odometry, sensor_msgs/Imu, sensor_msgs/JointState, DESIGN.md
                             # "Recorded sensors"); truth = reference_bag's /truth. Default auto.
    target_speed: 0.0        # driver target speed [m/s]; 0 = from the reference (truth info, or the
                             # fit from reference_bag's sensors). Needed with sensors and no
                             # reference_bag. Default 0.
    sensor_timeout: 10.0     # after the final wrench window, wait at most this long for the sensor
                             # messages up to the drive's end (a lost reliable message comes back
                             # with the writer's next heartbeat, ~3 s) [s]. Default 10.
    report_progress: true    # publish progress on replay/progress (credit pacing of a burst replay).
                             # Default true.
