"""exo_msgs_py: the message contract of the node graph.

- :mod:`exo_msgs_py.topics`: topic, service, node and parameter names; joint names per robot.
- :mod:`exo_msgs_py.qos`: QoS profiles.
- :mod:`exo_msgs_py.convert`: numpy <-> message conversions.

See ``exo_msgs_py/README.md`` for the table of topics, types, QoS and units.
"""
