# Error model of a test vehicle's recorded chassis and wheel sensors (issue 9), used by
# roadcalc_ros.core.models.sensors.simulate_sensors (roadcalc measure --sensors ...).
# The values equal roadcalc_ros.core.models.sensors.DEFAULT_ERROR_MODEL (a test checks it).
# Units SI. Every sensor has its own rate [Hz] (samples at t0 + k / rate of the true motion)
# and time offset [s] (stamp = true sampling time + offset, same clock as the wrenches).
# Random numbers: the sensors' own stream (seed, 0x5E45), one child stream per sensor.
ins:                          # /chassis/odom (nav_msgs/Odometry), e.g. a GNSS-aided INS
  rate: 100.0
  time_offset: 0.0
  position_noise: 0.002       # m, white, std per sample
  position_wander: 0.01       # m, Gauss-Markov std (about a centimetre)
  position_wander_time: 30.0  # s, its correlation time
  attitude_noise: 2.0e-4      # rad, white, std per sample
  attitude_wander: 5.0e-4     # rad, Gauss-Markov std
  attitude_wander_time: 30.0  # s
  velocity_noise: 0.01        # m/s, white (linear twist)
  angular_noise: 1.0e-3       # rad/s, white (angular twist)
imu:                          # /chassis/imu (sensor_msgs/Imu, no orientation), MEMS grade
  rate: 200.0
  time_offset: 0.0
  gyro_noise_density: 3.5e-5  # rad/s/sqrt(Hz), ONE-SIDED (= 0.12 deg/sqrt(h)); std per
                              # sample = density * sqrt(rate / 2); Allan dev. = density/sqrt(2 tau)
  gyro_bias: 1.0e-4           # rad/s, std of the constant bias (per axis, per drive)
  gyro_bias_instability: 1.0e-5   # rad/s, Gauss-Markov std
  gyro_bias_time: 100.0       # s, its correlation time
  accel_noise_density: 6.0e-4 # m/s^2/sqrt(Hz), one-sided (~60 ug/sqrt(Hz))
  accel_bias: 0.01            # m/s^2, constant bias std (~1 mg)
  accel_bias_instability: 2.0e-4  # m/s^2, Gauss-Markov std
  accel_bias_time: 100.0      # s
wheels:                       # /spindle/joint_states from the transducers' encoders
  rate: 1000.0
  time_offset: 0.0
  resolution: 4096            # counts per revolution (angle rounded to the nearest count)
