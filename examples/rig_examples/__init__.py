"""Example plug-ins for the rig (docs/plugins.md): a Cartesian impedance control law for the
servo DSP (impedance.CartesianImpedance) and a first-order low-pass force filter for the
host (lowpass.FirstOrderLowPass). config/experiments/impedance-example.toml selects both:

    rig run --experiment impedance-example [--clock inline|virtual|wall]

They use only the rig's public plug-in interfaces (servo_dsp.law_api, shared.force_filter),
as a law or filter of your own package would."""
