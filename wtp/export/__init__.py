"""Taking a taught program out of wtp: the replay's trajectory as CSV, ROS 2 (MCAP, YAML) or a KUKA KRL program."""
