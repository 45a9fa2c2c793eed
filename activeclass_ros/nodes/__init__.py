"""ROS 2 nodes: thin adapters between ``activeclass_msgs`` and the ROS-free core."""
