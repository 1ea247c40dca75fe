"""tracker_node package."""
