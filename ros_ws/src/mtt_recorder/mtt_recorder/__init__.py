"""mtt_recorder package: the MCAP writer and its node."""
