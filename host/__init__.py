"""The host CPU's program: run-time executive, trajectories and their download, force
forwarding from the sensor's DPRAM to the servo's, and the mode 4/5 filters."""
