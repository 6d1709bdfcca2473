"""The servo DSP: the 250 Hz control laws and their event-based switching (built by the
"Controllers, trajectories, signal chain" issue)."""
