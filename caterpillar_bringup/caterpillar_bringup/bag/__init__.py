"""Recordings: MCAP in the rosbag2 layout (profile ros2, ros2msg schemas, cdr messages)."""
