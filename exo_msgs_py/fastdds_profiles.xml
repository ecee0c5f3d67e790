<?xml version="1.0" encoding="UTF-8" ?>
<!-- The graph's Fast DDS defaults (exo_msgs_py/fastdds.py applies this file when the user
     set no profiles file of their own; docs/safety.md, "Bad-input floods").

     heartbeat_period: a reliable writer's periodic heartbeat is what makes a reader ask
     again for a sample lost in transport (a receive buffer that a flood overflowed). Fast
     DDS's default is 3 s, and a reliable reader delivers a writer's samples in order: one
     lost lockstep state held the whole graph for up to 3 s (issue #17: the flooded lockstep
     graph crawled at about a step per second). 10 ms: a lost sample is repaired within
     about a control period's multiple, at the cost of one heartbeat per writer and matched
     reader every 10 ms while samples are unacknowledged (none when all are). -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <data_writer profile_name="exo_default_data_writer" is_default_profile="true">
      <times>
        <heartbeat_period>
          <sec>0</sec>
          <nanosec>10000000</nanosec>
        </heartbeat_period>
      </times>
    </data_writer>
  </profiles>
</dds>
