"""The surveillance domains of the paper (Sections 5.2-5.3): ROS-free models and simulators."""
