"""mtt_msgs_py package."""
