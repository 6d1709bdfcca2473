"""The force-sensor DSP: samples the sensor's ADC at its own rate and turns gauge counts
into a calibrated, compensated wrench (built by the "Controllers, trajectories, signal
chain" issue)."""
