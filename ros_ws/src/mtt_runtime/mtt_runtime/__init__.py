"""mtt_runtime package: what every team node shares."""
