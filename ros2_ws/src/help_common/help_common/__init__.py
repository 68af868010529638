"""The fleet's wire contract: names, QoS, plain types, conversions, constants, capabilities.

Every package that talks over DDS imports its names and QoS from here, so both ends of a topic
agree by construction. Plain modules (``capabilities``, ``constants``, ``types``) import no rclpy;
``qos``, ``convert`` and ``node_main`` need the ROS Python libraries.
"""
