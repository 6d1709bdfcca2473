"""What two or more rig processes use: config loading, and (later) DPRAM, clocks, records."""
