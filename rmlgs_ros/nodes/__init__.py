"""ROS 2 nodes of RMLGS: thin adapters over ``rmlgs_ros.core``."""
