<?xml version="1.0" encoding="UTF-8" ?>
<!-- roadcalc_ros: Fast DDS default profile for the suite's processes (used when neither
     FASTDDS_DEFAULT_PROFILES_FILE nor a DEFAULT_FASTDDS_PROFILES.xml in the working directory
     names one; ROADCALC_DDS_PROFILE=0 turns it off). A RELIABLE writer repairs a sample that a
     reader missed (e.g. a socket buffer overflowing in a burst of sensor messages) when the
     reader answers its next heartbeat: Fast DDS's default period is 3 s, which stalled
     seven-process bursts by 3 s in about 1 of 5 runs; 50 ms repairs it at once (issue 12). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="roadcalc_default_writer" is_default_profile="true">
      <times>
        <heartbeat_period><sec>0</sec><nanosec>50000000</nanosec></heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
