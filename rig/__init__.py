"""The bench around the emulated machine: the CLI, the launcher and the clocks' drivers,
the recorder, the run summary, the benches, reports, sweeps, the latency benchmark and
the free-impact study. It sits above the four boards (plant, force_dsp, host, servo_dsp)
and shared/; none of them imports it."""
