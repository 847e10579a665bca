<?xml version="1.0" encoding="UTF-8" ?>
<!-- roadcalc_ros: Fast DDS default profile for the suite's processes (used when neither
     FASTDDS_DEFAULT_PROFILES_FILE nor a DEFAULT_FASTDDS_PROFILES.xml in the working directory
     names one; ROADCALC_DDS_PROFILE=0 turns it off).
     - heartbeat_period: a RELIABLE writer repairs a sample that a reader missed (e.g. a socket
       buffer overflowing in a burst of sensor messages) when the reader answers its next
       heartbeat: Fast DDS's default period is 3 s, which stalled seven-process bursts by 3 s in
       about 1 of 5 runs; 50 ms repairs it at once (issue 12).
     - resourceLimitsQos: KEEP_ALL keeps all (DDS's LENGTH_UNLIMITED, -1). Fast DDS's default
       limit of 5000 samples per writer and reader makes a RELIABLE, KEEP_ALL, VOLATILE writer
       discard its oldest unacknowledged samples once 5000 are in flight, without an error: a
       subscriber that fell 5000 messages behind (a burst of 1 kHz joint states) lost the rest.
       DESIGN.md: a burst replay loses nothing for any RELIABLE, KEEP_ALL subscriber. The
       histories still allocate as samples arrive (allocated_samples), not up front. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="roadcalc_default_writer" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>-1</max_samples>
          <max_samples_per_instance>-1</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
      <times>
        <heartbeat_period><sec>0</sec><nanosec>50000000</nanosec></heartbeat_period>
      </times>
    </data_writer>
    <data_reader profile_name="roadcalc_default_reader" is_default_profile="true">
      <topic>
        <resourceLimitsQos>
          <max_samples>-1</max_samples>
          <max_samples_per_instance>-1</max_samples_per_instance>
        </resourceLimitsQos>
      </topic>
    </data_reader>
  </profiles>
</dds>
