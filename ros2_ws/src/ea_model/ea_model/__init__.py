"""Shared quadrotor model: what every package of the estimation-aware stack builds on (ROS-free)."""
