"""Recording RhoMorph runs to rosbag2 (MCAP) and reproducing the paper's experiments."""
