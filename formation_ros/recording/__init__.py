"""Recordings: MCAP files in rosbag2's form (:mod:`.bag`) and recorded runs read back for
scoring and plotting (:mod:`.recorded`).  No rclpy here: a bag is scored on a machine with
no ROS at all (a test holds that)."""
