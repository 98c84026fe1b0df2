"""ROS side shared by the graph's nodes: conversions, guards, QoS and parameters (imports rclpy).

The maths lives in ea_model and the other packages' ROS-free modules; only ``*_node.py`` modules,
the recorder/replay and the bag tools import this package.
"""
