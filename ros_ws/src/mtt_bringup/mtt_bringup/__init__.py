"""mtt_bringup: the team's scenario, headless engine, orchestration, commands and recordings."""
