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

  Transports: the same two Fast DDS uses by default (shared memory, then UDPv4), with a larger
  shared-memory port queue and segment. A node's port takes every message sent to it, all
  topics together: the recorder's receives ~8000 a second, so the default 512 descriptors
  overflow when its (normally scheduled) receive thread waits some 60 ms for a core behind
  the SCHED_FIFO loop, and each loss makes the writers re-send it from their real-time
  threads, or lose it once their 1 s history has moved on (README, issue 17: 0-392 drops and
  up to 3.6 s of CPU in 20 s in the writers' dds.asyn threads before; 0 drops after).
  port_queue_capacity 16384: 2 s of the recorder's traffic (~0.4 MB of descriptors).
  segment_size 4 MiB (default 512 kB): the writer's buffers that slow readers still hold.
-->
<profiles xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <transport_descriptors>
    <transport_descriptor>
      <transport_id>haptic_shm</transport_id>
      <type>SHM</type>
      <segment_size>4194304</segment_size>
      <port_queue_capacity>16384</port_queue_capacity>
    </transport_descriptor>
    <transport_descriptor>
      <transport_id>haptic_udp</transport_id>
      <type>UDPv4</type>
    </transport_descriptor>
  </transport_descriptors>
  <participant profile_name="haptic_graph_participant" is_default_profile="true">
    <rtps>
      <userTransports>
        <transport_id>haptic_shm</transport_id>
        <transport_id>haptic_udp</transport_id>
      </userTransports>
      <useBuiltinTransports>false</useBuiltinTransports>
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
