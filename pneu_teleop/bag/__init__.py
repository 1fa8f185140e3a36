"""Writing, reading, recovering and analysing rosbag2 bags with MCAP storage (DESIGN 8)."""
