rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    roadcalc_ros.file_topics.var1_isoC_50kmh_10s_sensors.mcap: /chassis/odom,/chassis/imu,/spindle/joint_states
  duration:
    nanoseconds: 10000000000
  files:
  - duration:
      nanoseconds: 10000000000
    message_count: 250026
    path: var1_isoC_50kmh_10s.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  - duration:
      nanoseconds: 10000000000
    message_count: 13003
    path: var1_isoC_50kmh_10s_sensors.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 263029
  relative_file_paths:
  - var1_isoC_50kmh_10s.mcap
  - var1_isoC_50kmh_10s_sensors.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 10001
    topic_metadata:
      name: /spindle/fl/wrench
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 10001
    topic_metadata:
      name: /spindle/fr/wrench
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 10001
    topic_metadata:
      name: /spindle/rl/wrench
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 10001
    topic_metadata:
      name: /spindle/rr/wrench
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/WrenchStamped
      type_description_hash: RIHS01_8dc3deaf06b2ab281f9f9a742a8961c328ca7cec16e3fd6586d3a5c83fa78f77
  - message_count: 10001
    topic_metadata:
      name: /truth/chassis/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: roadcalc_ros/msg/SpindleState
      type_description_hash: RIHS01_7a23b606c8cb3dcc783a1fdf1e94b16226ccbb1ee278bb9688f5b93427fa15f4
  - message_count: 10001
    topic_metadata:
      name: /truth/fl/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: roadcalc_ros/msg/SpindleState
      type_description_hash: RIHS01_7a23b606c8cb3dcc783a1fdf1e94b16226ccbb1ee278bb9688f5b93427fa15f4
  - message_count: 10001
    topic_metadata:
      name: /truth/fr/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: roadcalc_ros/msg/SpindleState
      type_description_hash: RIHS01_7a23b606c8cb3dcc783a1fdf1e94b16226ccbb1ee278bb9688f5b93427fa15f4
  - message_count: 10001
    topic_metadata:
      name: /truth/rl/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: roadcalc_ros/msg/SpindleState
      type_description_hash: RIHS01_7a23b606c8cb3dcc783a1fdf1e94b16226ccbb1ee278bb9688f5b93427fa15f4
  - message_count: 10001
    topic_metadata:
      name: /truth/rr/state
      offered_qos_profiles: []
      serialization_format: cdr
      type: roadcalc_ros/msg/SpindleState
      type_description_hash: RIHS01_7a23b606c8cb3dcc783a1fdf1e94b16226ccbb1ee278bb9688f5b93427fa15f4
  - message_count: 10001
    topic_metadata:
      name: /truth/fl/road
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/fr/road
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/rl/road
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/rr/road
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/fl/contact
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/fr/contact
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/rl/contact
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/rr/contact
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/PointStamped
      type_description_hash: RIHS01_4c0296af86e01e562e9e0405d138a01537247580076c58ea38d7923ac1045897
  - message_count: 10001
    topic_metadata:
      name: /truth/fl/drive_torque
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/fr/drive_torque
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/rl/drive_torque
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/rr/drive_torque
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/fl/tire_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/fr/tire_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/rl/tire_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 10001
    topic_metadata:
      name: /truth/rr/tire_state
      offered_qos_profiles: []
      serialization_format: cdr
      type: geometry_msgs/msg/Vector3Stamped
      type_description_hash: RIHS01_d4829622288cbb443886e7ea94ea5671a3b1be6bab4ad04224432a65f7d7887a
  - message_count: 1
    topic_metadata:
      name: /truth/info
      offered_qos_profiles: []
      serialization_format: cdr
      type: std_msgs/msg/String
      type_description_hash: RIHS01_df668c740482bbd48fb39d76a70dfd4bd59db1288021743503259e948f6b1a18
  - message_count: 1001
    topic_metadata:
      name: /chassis/odom
      offered_qos_profiles: []
      serialization_format: cdr
      type: nav_msgs/msg/Odometry
      type_description_hash: RIHS01_3cc97dc7fb7502f8714462c526d369e35b603cfc34d946e3f2eda2766dfec6e0
  - message_count: 2001
    topic_metadata:
      name: /chassis/imu
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/Imu
      type_description_hash: RIHS01_7d9a00ff131080897a5ec7e26e315954b8eae3353c3f995c55faf71574000b5b
  - message_count: 10001
    topic_metadata:
      name: /spindle/joint_states
      offered_qos_profiles: []
      serialization_format: cdr
      type: sensor_msgs/msg/JointState
      type_description_hash: RIHS01_a13ee3a330e346c9d87b5aa18d24e11690752bd33a0350f11c5882bc9179260e
  version: 9
