"""Thin ROS 2 adapters around the core library: the codec and the nodes."""
