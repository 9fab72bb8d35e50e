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
</profiles>
