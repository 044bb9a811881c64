"""
RMLGS (Robot-Moving Light-Goal System) as a ROS 2 package.

``rmlgs_ros.core`` is pure Python + numpy (no rclpy); ``rmlgs_ros.nodes`` holds the thin ROS 2
adapters over it.
"""

__version__ = '0.1.0'
