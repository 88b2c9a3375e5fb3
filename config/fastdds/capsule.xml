<?xml version="1.0" encoding="UTF-8" ?>
<!--
  Fast DDS (rmw_fastrtps_cpp) defaults for every process of the suite: the venv's Python
  (tools/venv_hook.py) and tools/env.sh point FASTRTPS_DEFAULT_PROFILES_FILE here unless it is
  already set (a lab's own profile wins). Timing only: transports, peers and the discovery
  range stay rmw's (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST: every datagram to 127.0.0.1, as
  without this file; checked with strace, see tests/test_fastdds_profile.py).

  heartbeatPeriod: a reliable writer asks its readers to acknowledge every 0.1 s, not every 3 s
  (Fast DDS's default). A writer that sends little (the controller's last /coil/command) is
  acknowledged only at its next heartbeat, so every drain before a node exits
  (capsule_graph.handshake.wait_acked) waited up to 3 s: the controller exited 2.9 s after its
  SIGINT, with this file 0.4 s. A repair of a lost sample waits for it as well.

  initialAnnouncements: a new participant announces itself 10 times 50 ms apart (Fast DDS: 5
  times 0.1 s), so one that starts while another is still creating its sockets is found in
  the first 0.5 s, not at the next periodic announcement (3 s): a producer matched the
  recorder 1.7-2.5 s after its READY, with this file 0.2 s.

  leaseAnnouncement: after those, a participant announces itself every 0.2 s (Fast DDS: 3 s).
  Discovery is one-way at first: a participant that starts after another's first announcements
  are over knows of it only at its next periodic one. The demo starts the simulator and the
  controller before the recorder, so one of them waited for the other up to 3 s: from the
  recorder's READY to the simulator running took 1.85-3.05 s (5 demos), with 0.2 s 0.41-0.97 s,
  and a 1 s demo 9.0-10.1 s of wall time, with 0.2 s 6.7-7.4 s. It costs each participant about
  5 ms of CPU a second (6 idle nodes on one domain: 3.0 ms/s each with 3 s, 7.8 with 0.2 s).
  The lease (how long a silent participant stays on the graph) stays Fast DDS's 20 s.
-->
<dds xmlns="http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles">
  <profiles>
    <participant profile_name="capsule_participant" is_default_profile="true">
      <rtps>
        <builtin>
          <discovery_config>
            <initialAnnouncements>
              <count>10</count>
              <period><sec>0</sec><nanosec>50000000</nanosec></period>
            </initialAnnouncements>
            <leaseAnnouncement><sec>0</sec><nanosec>200000000</nanosec></leaseAnnouncement>
          </discovery_config>
        </builtin>
      </rtps>
    </participant>
    <data_writer profile_name="capsule_writer" is_default_profile="true">
      <times>
        <heartbeatPeriod><sec>0</sec><nanosec>100000000</nanosec></heartbeatPeriod>
      </times>
    </data_writer>
  </profiles>
</dds>
