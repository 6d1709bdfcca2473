"""The host CPU: user interface, run-time executive, trajectories,
force forwarding and the mode 4/5 filters. The rig's launcher and CLI live here."""
