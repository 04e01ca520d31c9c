"""Recording and playback in rosbag2's MCAP format: recorder, player, writer, reader, recover."""
