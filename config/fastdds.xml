<?xml version="1.0" encoding="UTF-8"?>
<!--
  Fast DDS writer timing for ukf_orientation's replays (the player at rate 0).

  The player paces a rate-0 replay by what its reliable subscribers have acknowledged (it
  never runs more than half its history ahead of them, so nothing is overwritten). A
  reader acknowledges when the writer sends a heartbeat; Fast DDS's default heartbeat
  period of 3 s caps such a replay across processes at (history / 2) per 3 s. 20 ms lifts
  the cap above what the filter processes. Only timing changes: the QoS (reliability,
  history, durability) stays what the nodes ask for.

  The player and `ukf-orientation run` use this file when neither FASTRTPS_DEFAULT_PROFILES_FILE
  nor FASTDDS_DEFAULT_PROFILES_FILE is set; set one of them to use your own.
-->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="ukf_orientation_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod>
          <sec>0</sec>
          <nanosec>20000000</nanosec>
        </heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
