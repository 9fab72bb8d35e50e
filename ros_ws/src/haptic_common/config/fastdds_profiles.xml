<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS participant profile of the haptic graph's nodes (haptic_common.dds_profile): used
  when the environment names no profile of its own (FASTRTPS_DEFAULT_PROFILES_FILE) and the
  RMW is Fast DDS. Only what differs from Fast DDS's defaults is set.

  leaseAnnouncement (default 3 s): how often a participant announces itself to the others. A
  participant that starts while the graph runs (a restarted node) learns of a running one,
  here, mostly from that one's periodic announcement, not from its answer to the newcomer's
  first announcements: a restarted node's subscriptions then waited 1.9-2.6 s for the
  driver's leg_states, 0.14-0.85 s with 0.5 s (README, issue 13: restart time). Costs each
  participant one ~1 kB datagram per known participant every 0.5 s.
  heartbeatPeriod (default 3 s): how often a reliable writer tells its readers what it has,
  which is when a reader that missed a sample (a full shared-memory port while it was busy)
  asks for it again, and until then holds the later samples back. At the end of a lockstep
  run the last ~0.6 s of two topics then never reached the recorder (580 of 7000 samples).
  A reliable subscriber kept from its process for a moment and then let go had all 3000
  samples back after 5.1-5.2 s with 3 s, 0.45-2.0 s with 0.1 s (2 runs each). Costs a small
  datagram per reliable writer and matched reader every 0.1 s.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <participant profile_name="haptic_graph_participant" is_default_profile="true">
    <rtps>
      <builtin>
        <discovery_config>
          <leaseAnnouncement>
            <sec>0</sec>
            <nanosec>500000000</nanosec>
          </leaseAnnouncement>
        </discovery_config>
      </builtin>
    </rtps>
  </participant>
  <data_writer profile_name="haptic_graph_writer" is_default_profile="true">
    <times>
      <heartbeatPeriod>
        <sec>0</sec>
        <nanosec>100000000</nanosec>
      </heartbeatPeriod>
    </times>
  </data_writer>
</profiles>
