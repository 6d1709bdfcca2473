"""Every key of a rig config, declared once: its type, default, unit, range and a line of
doc, as pydantic models, one per TOML table. pydantic gives strict validation (an int is
taken for a float, nothing else is converted), unknown keys refused (extra="forbid"), the
JSON Schema editors use for config/*.toml, and attribute access (cfg.plant.arm.p1).

The checks that span several keys are RigConfig._check_together, the one place for them.
shared/config.py reads and layers files and --set values over these defaults and words
the errors; config/rig.toml is these defaults written out with their comments (a test
keeps the two equal)."""

from __future__ import annotations

import math
from typing import Annotated, Any, Literal

import numpy as np
from pydantic import (
    AfterValidator,
    AllowInfNan,
    BaseModel,
    ConfigDict,
    Field,
    Strict,
    ValidationInfo,
    model_validator,
)

# A number: an int is taken for it (and becomes a float), a bool or a string is not;
# inf and nan are refused.
Float = Annotated[float, Strict(), AllowInfNan(False)]
Int = Annotated[int, Strict()]
Bool = Annotated[bool, Strict()]
Str = Annotated[str, Strict()]

NonNegative = Annotated[Float, Field(ge=0.0)]
Positive = Annotated[Float, Field(gt=0.0)]

# A built-in name or an import path 'module.path:Name' (shared/plugins.py imports it at
# start-up); the pattern is what editors see, _plugin_name what the loader checks.
_PLUGIN_PATTERN = r"^([A-Za-z_][\w]*(\.[A-Za-z_][\w]*)*:[A-Za-z_][\w]*|[a-z]+)$"


def _plugin_name(board: str | None) -> AfterValidator:
    """A check that the value names one of board's built-in filters or an import path."""

    def check(value: str) -> str:
        from shared.plugins import BUILTIN_FILTERS, is_import_path

        names = BUILTIN_FILTERS.get(board, {}) if board else {}
        if value in names or is_import_path(value):
            return value
        choices = (", ".join(sorted(names)) + " or ") if names else ""
        raise ValueError(f"expected {choices}an import path 'module.path:Name', got {value!r}")

    return AfterValidator(check)


def _free_value(value: Any, key: str = "") -> Any:
    """A plug-in parameter's value: a TOML scalar or a list of them, finite."""
    if isinstance(value, list):
        return [_free_value(v, f"{key}[{i}]") for i, v in enumerate(value)]
    where = f"{key}: " if key else ""
    if isinstance(value, float) and not math.isfinite(value):
        raise ValueError(f"{where}must be finite, got {value}")
    if not isinstance(value, (bool, int, float, str)):
        raise ValueError(f"{where}expected a number, boolean, string or list, got "
                         f"{type(value).__name__}")
    return value


def _free_table(table: dict[str, Any]) -> dict[str, Any]:
    for name, value in table.items():
        try:
            _free_value(value)
        except ValueError as e:
            raise ValueError(f"{name}: {e}") from None
    return table


def _injections(events: list[str]) -> list[str]:
    from shared.inject import InjectError, parse_injection

    for i, text in enumerate(events):
        try:
            parse_injection(text, f"item {i}")
        except InjectError as e:
            raise ValueError(str(e)) from None
    return events


# The parameters of a plug-in (its Params): checked against the class at start-up.
FreeTable = Annotated[dict[str, Any], AfterValidator(_free_table)]


def key(default: Any, doc: str, unit: str | None = None, *, length: int | None = None,
        schema: dict[str, Any] | None = None, **bounds: Any) -> Any:
    """One key's declaration: default, a line of doc, its unit (shown in the JSON Schema),
    a list's fixed length, the bounds of a scalar (ge, gt, le, lt; min_length of a list)
    and what else the JSON Schema should say of it."""
    extra: dict[str, Any] = {"unit": unit} if unit else {}
    extra.update(schema or {})
    if length is not None:
        bounds.update(min_length=length, max_length=length)
    return Field(default, description=doc, json_schema_extra=extra or None, **bounds)


class _Table(BaseModel):
    """A TOML table of the config: strict, closed (unknown keys refused) and read-only."""

    model_config = ConfigDict(extra="forbid", frozen=True, validate_default=False)


# ---------------------------------------------------------------------------- [plant]


class Arm(_Table):
    """[plant.arm]: the two-link direct-drive arm."""

    p1: Float = key(3.162, "coupled inertia parameter beta_1 (thesis value)", "kg m^2",
                    gt=0.0)
    p2: Float = key(0.12, "coupled inertia parameter beta_2 (thesis value)", "kg m^2",
                    gt=0.0)
    p3: Float = key(0.18, "coupled inertia parameter beta_3 (thesis value)", "kg m^2",
                    ge=0.0)
    l1: Float = key(0.36, "link 1: base axis to elbow (ours; the thesis gives none)", "m",
                    gt=0.0)
    l2: Float = key(0.30, "link 2: elbow to tool tip (ours; the thesis gives none)", "m",
                    gt=0.0)


class Friction(_Table):
    """[plant.friction]: joint friction the controllers do not model."""

    viscous: list[NonNegative] = key([0.05, 0.02], "viscous friction of joints 1 and 2",
                                     "N m s/rad", length=2)
    coulomb: list[NonNegative] = key([0.4, 0.1], "Coulomb friction of joints 1 and 2, "
                                     "smoothed by tanh(qd / smoothing_rad_s)", "N m", length=2)
    smoothing_rad_s: Float = key(0.002, "joint speed that smooths the Coulomb term (keeps "
                                 "the ODE Lipschitz)", "rad/s", gt=0.0)


class Motor(_Table):
    """[plant.motor]: the direct-drive motors and their amplifiers."""

    torque_limit: list[Positive] = key([245.0, 40.0], "peak torque of the base and elbow "
                                       "motors; the amplifier saturates there", "N m",
                                       length=2)
    speed_limit_rev_s: Float = key(3.0, "top joint speed the plan may ask for", "rev/s",
                                   gt=0.0)


class Resolver(_Table):
    """[plant.resolver]: the joint position sensors."""

    counts_per_rev: list[Annotated[Int, Field(ge=1)]] = key(
        [156400, 156400], "resolver counts per revolution of joints 1 and 2", length=2)


class Integration(_Table):
    """[plant.integration]: the plant's ODE solver."""

    step_s: Float = key(1e-4, "fixed RK4 step (docs/plant.md justifies it against the "
                        "contact stiffness)", "s", ge=1e-7, le=1e-3)


class WallSurface(_Table):
    """[plant.wall]: the straight wall x + y tan(alpha) = d."""

    alpha_rad: Float = key(0.0460, "the wall's tilt alpha", "rad", ge=-1.0, le=1.0)
    d_believed_m: Float = key(0.513, "the wall's distance d as the planner believes it",
                              "m", gt=0.0)
    zeta_m: Float = key(0.005, "how much nearer the true wall is than believed (d - zeta)",
                        "m", ge=0.0, le=0.05)


class Cylinder(_Table):
    """[plant.cylinder]: the steel cylinder, the robot outside it."""

    center_m: list[Float] = key([0.55, 0.0], "the cylinder's axis in the base frame (ours: "
                                "its facing arc lies well inside the reach)", "m", length=2)
    radius_m: Float = key(0.08, "the cylinder's radius", "m", gt=0.0)
    stiffness: Float = key(1.5e6, "the cylinder's contact stiffness k: solid steel in a vice "
                           "does not bend, the tool holder and the sensor give (docs/plant.md)",
                           "N/m^exponent", gt=0.0)
    damping_s_per_m: Float = key(30.0, "the cylinder's Hunt-Crossley damping c", "s/m",
                                 ge=0.0)


class Contact(_Table):
    """[plant.contact]: Hunt-Crossley penalty contact f_n = k d^m (1 + c d'), clipped at 0."""

    surface: Literal["cylinder", "none", "wall"] = key(
        "wall", "the workpiece the tip can touch: wall, cylinder or none")
    stiffness: Float = key(1.2e5, "the wall's penalty stiffness k: an aluminium sheet in a "
                           "vice, which bends (docs/plant.md)", "N/m^exponent", gt=0.0)
    exponent: Float = key(1.0, "exponent m of the penetration", ge=1.0, le=2.0)
    damping_s_per_m: Float = key(1.2, "the wall's Hunt-Crossley damping c (5 % of critical "
                                 "at 45 N)", "s/m", ge=0.0)
    loss_gap_m: Float = key(1.0e-5, "hysteresis of the true contact state: contact starts "
                            "at penetration > 0 and is lost once the tip is this far out",
                            "m", ge=0.0)
    slip_smoothing_m_s: Float = key(1.0e-4, "tangential speed that smooths sign(v_t) in the "
                                    "friction and grinding forces", "m/s", gt=0.0)


class SurfaceFinish(_Table):
    """[plant.surface_finish]: burrs, Gaussian bumps at seeded places along the surface."""

    burr_height_m: Float = key(2.0e-7, "height of a burr", "m", ge=0.0, le=1e-3)
    burr_width_m: Float = key(2.0e-3, "width of a burr", "m", gt=0.0)
    burr_spacing_m: Float = key(0.01, "mean distance between burrs", "m", gt=0.0)
    burr_span_m: Float = key(0.4, "length of surface the burrs are spread over", "m", ge=0.0)


class Tool(_Table):
    """[plant.tool]: the finishing tool, its air motor, bearing and mount."""

    finishing_mode: Int = key(0, "0: plain surface following (friction against travel), "
                              "1: finishing mode 1 (f_t along travel), 2: finishing mode 2 "
                              "(f_t against travel)", ge=0, le=2)
    friction_coefficient: Float = key(0.0, "Coulomb coefficient of tip on surface "
                                      "(finishing mode 0)", ge=0.0, le=2.0)
    grinding_coefficient_mode1: Float = key(0.8, "ratio xi of grinding to normal force in "
                                            "finishing mode 1", ge=0.0, le=5.0)
    grinding_coefficient_mode2: Float = key(1.2, "ratio xi of grinding to normal force in "
                                            "finishing mode 2", ge=0.0, le=5.0)
    stall_force_N: Float = key(60.0, "largest grinding force the air motor drives before it "
                               "stalls (finishing only)", "N", gt=0.0)
    running: Bool = key(True, "whether the air vane motor turns (its unbalance shakes the "
                        "sensor at 1x and 2x the shaft speed)")
    speed_rpm: Float = key(21450.0, "the air motor's shaft speed", "rpm", ge=0.0, le=60000.0)
    unbalance_N: Float = key(1.0, "the motor's unbalance force at 1x the shaft speed", "N",
                             ge=0.0)
    unbalance_2x_N: Float = key(0.8, "the motor's unbalance force at 2x the shaft speed",
                                "N", ge=0.0)
    bearing_runout_m: Float = key(1.0e-7, "radial runout of the tip's bearing, which "
                                  "modulates penetration", "m", ge=0.0, le=1e-4)
    bearing_freq_hz: Float = key(180.0, "frequency of the bearing's runout", "Hz", ge=0.0)
    mount_mass_kg: Float = key(0.0, "tool mass beyond the compliant mount (plant/mount.py; "
                               "0: the tool is rigid on the sensor; studied: 0.8)", "kg",
                               ge=0.0, le=1.5)
    mount_stiffness_N_m: Float = key(2.0e6, "the mount's stiffness along the surface normal "
                                     "(sensor flexure, flange and holder in series)", "N/m",
                                     gt=0.0)
    mount_damping_N_s_m: Float = key(126.0, "the mount's structural damping (126: 5 % of "
                                     "critical with 0.8 kg)", "N s/m", ge=0.0)


class Sensor(_Table):
    """[plant.sensor]: the six-axis strain-gauge force sensor and its electronics."""

    tip_offset_m: Float = key(0.10, "sensor origin to tool tip along link 2 (sensor x)", "m",
                              ge=0.0)
    tool_weight_N: Float = key(12.0, "tool weight hanging on the sensor along -z", "N",
                               ge=0.0)
    tool_com_m: Float = key(0.06, "the tool's centre of mass along sensor x", "m")
    analog_cutoff_hz: Float = key(500.0, "cut-off of each bridge amplifier's 2nd-order "
                                  "Butterworth low-pass", "Hz", ge=1.0)
    noise_v: Float = key(0.002, "electrical noise on each bridge, RMS, white over the plant "
                         "step's bandwidth", "V", ge=0.0)
    adc_bits: Int = key(12, "resolution of the ADC over +-adc_range_v", ge=4, le=24)
    adc_range_v: Float = key(10.0, "the ADC's input range (+-)", "V", gt=0.0)
    bias_v: list[Float] = key([0.12, -0.08, 0.31, 0.05, -0.04, 0.02],
                              "offset of each of the six bridges", "V", length=6)
    drift_v_per_c: list[Float] = key([0.004, -0.003, 0.006, 0.001, 0.002, -0.001],
                                     "each bridge's offset drift with temperature", "V/degC",
                                     length=6)
    ambient_c: Float = key(22.0, "ambient temperature of the sensor", "degC")
    warmup_rise_c: Float = key(3.0, "the sensor's temperature rise as it warms up", "degC")
    warmup_time_constant_s: Float = key(300.0, "time constant of the warm-up", "s", gt=0.0)
    calibration: list[Annotated[list[Float], Field(min_length=6, max_length=6)]] = key(
        [[20.0, 0.4, -0.3, 0.2, 0.1, -0.2],
         [0.3, 20.0, 0.2, -0.1, 0.3, 0.1],
         [-0.2, 0.1, 40.0, 0.3, -0.2, 0.4],
         [0.02, -0.01, 0.03, 2.0, 0.04, 0.01],
         [-0.01, 0.03, 0.02, 0.03, 2.0, -0.02],
         [0.01, 0.02, -0.01, 0.02, 0.01, 2.0]],
        "wrench (Fx, Fy, Fz N; Mx, My, Mz N m) = calibration @ gauge volts", length=6)


class Plant(_Table):
    """[plant]: the emulated arm, its workpiece, tool and sensor."""

    arm: Arm = Field(default_factory=Arm)
    friction: Friction = Field(default_factory=Friction)
    motor: Motor = Field(default_factory=Motor)
    resolver: Resolver = Field(default_factory=Resolver)
    integration: Integration = Field(default_factory=Integration)
    wall: WallSurface = Field(default_factory=WallSurface)
    cylinder: Cylinder = Field(default_factory=Cylinder)
    contact: Contact = Field(default_factory=Contact)
    surface_finish: SurfaceFinish = Field(default_factory=SurfaceFinish)
    tool: Tool = Field(default_factory=Tool)
    sensor: Sensor = Field(default_factory=Sensor)


# ----------------------------------------------------------------------------- [task]

SegmentTimes = list[Annotated[Float, Field(gt=0.0, le=100.0)]]


class SurfaceTask(_Table):
    """[task.wall]: the complete task C-D-A-B-E-C on the wall."""

    speed_low_mps: Float = key(0.068, "tip speed along A-B at low speed", "m/s", gt=0.0,
                               le=1.0)
    speed_high_mps: Float = key(0.14, "tip speed along A-B at high speed", "m/s", gt=0.0,
                                le=1.0)
    high_speed_time_scale: Float = key(0.5, "factor on every segment's time at high speed",
                                       gt=0.0, le=10.0)
    segment_times_s: SegmentTimes = key([2.0, 2.0, 4.0, 2.0, 2.0], "durations of C->D, "
                                        "D->A, A->B, B->E, E->C at low speed", "s", length=5)
    contact_centre_m: Float = key(0.0, "arc coordinate of the middle of A-B (0: the point "
                                  "nearest to or facing the base)", "m")
    standoff_m: Float = key(0.03, "stand-off of D and E from the believed surface", "m",
                            gt=0.0, le=0.2)
    preload_depth_m: Float = key(0.002, "how deep the plan presses the believed surface on "
                                 "A-B", "m", ge=0.0, le=0.02)
    preload_s: Float = key(0.25, "time after A at which the preload depth is reached", "s",
                           gt=0.0, le=10.0)
    reverse: Bool = key(False, "false: A -> B along +y; true: along -y (docs/control.md, "
                        "Travel direction)")


class CylinderTask(SurfaceTask):
    """[task.cylinder]: the complete task on the cylinder (the keys of [task.wall])."""

    speed_low_mps: Float = key(0.024, "tip speed along A-B at low speed", "m/s", gt=0.0,
                               le=1.0)
    speed_high_mps: Float = key(0.048, "tip speed along A-B at high speed", "m/s", gt=0.0,
                                le=1.0)
    segment_times_s: SegmentTimes = key([1.5, 1.5, 4.0, 1.5, 1.5], "durations of C->D, "
                                        "D->A, A->B, B->E, E->C at low speed", "s", length=5)
    # counter-clockwise the steel's friction couples through the elbow-up arm's inertia
    # against the normal reaction and the force loop flutters (docs/control.md)
    reverse: Bool = key(True, "A -> B clockwise (+y past the point facing the base, the "
                        "wall task's sense); false: counter-clockwise")


class Free1(_Table):
    """[task.free1]: free motion 1, a joint move and hold (no workpiece contact)."""

    home_rad: list[Float] = key([0.0, 0.0], "joint angles the move starts from", "rad",
                                length=2)
    target_rad: list[Float] = key([1.0471975511965976, 1.0471975511965976],
                                  "joint angles the move ends at", "rad", length=2)
    move_s: Float = key(1.0, "duration of the move", "s", gt=0.0, le=100.0)
    hold_s: Float = key(1.0, "time held at the target", "s", ge=0.0, le=100.0)


class Free2(_Table):
    """[task.free2]: free motion 2, a circle sized for persistent excitation."""

    center_m: list[Float] = key([0.39, 0.0], "the circle's centre (docs/control.md, Free "
                                "motion 2, says why)", "m", length=2)
    radius_m: Float = key(0.24, "the circle's radius", "m", gt=0.0, le=1.0)
    period_s: Float = key(4.0, "time for one circle", "s", gt=0.0, le=100.0)


class Task(_Table):
    """[task]: what the host plans."""

    kind: Literal["cylinder", "free-motion-1", "free-motion-2", "wall"] = key(
        "wall", "wall or cylinder (the complete task C-D-A-B-E-C), or free-motion-1 / "
        "free-motion-2 (no workpiece contact)")
    speed: Literal["high", "low"] = key("low", "which of the task's two speeds")
    cycles: Int = key(1, "how many times the task is run", ge=1, le=1000)
    force_N: Float = key(45.0, "desired normal force on the contact segment", "N", ge=0.0,
                         le=150.0)
    elbow: Literal["down", "up"] = key("up", "the arm's elbow posture")
    home_m: list[Float] = key([0.40, 0.0], "C, where each cycle starts and ends", "m",
                              length=2)
    torque_margin: Float = key(0.9, "fraction of each motor's peak torque the plan may use",
                               gt=0.0, le=1.0)
    min_sin_q2: Float = key(0.1, "Cartesian segments keep |sin q2| above this (away from "
                            "the singular points)", ge=0.0, le=1.0)
    wall: SurfaceTask = Field(default_factory=SurfaceTask)
    cylinder: CylinderTask = Field(default_factory=CylinderTask)
    free1: Free1 = Field(default_factory=Free1)
    free2: Free2 = Field(default_factory=Free2)


class Mode(_Table):
    """[mode]: which of the five integration modes (config/modes/ sets the rest)."""

    number: Int = key(5, "the integration mode, 1 to 5", ge=1, le=5)


# ---------------------------------------------------------------------- the processors

Gains = list[NonNegative]


class Servo(_Table):
    """[servo]: the servo DSP, its control law and interlocks."""

    law: Annotated[Str, _plugin_name(None)] = key(
        "servo_dsp.complete_task:CompleteTask", "the control law by import path "
        "'module.path:Name' (a ServoLaw, docs/plugins.md); the gains and choices of "
        "[servo] are the default law's",
        schema={"pattern": _PLUGIN_PATTERN})
    period_s: Float = key(0.004, "the servo's control period (250 Hz)", "s", ge=1e-4, le=0.1)
    compute_time_s: Float = key(0.0006, "dt: reading the force field and running the law; "
                                "the torque leaves this long after the tick", "s", gt=0.0,
                                le=0.1)
    control: Literal["direct", "transition"] = key(
        "transition", "transition: impact -> transition law -> stable contact -> constrained "
        "law; direct: the baseline, constrained law from the planned point A")
    direct_switch: Literal["impact", "planned"] = key(
        "planned", "where the direct switch happens: on the planned A-B, or at the first "
        "impact (docs/control.md)")
    motion_law: Literal["adaptive", "computed-torque"] = key(
        "adaptive", "unconstrained law: adaptive (Slotine-Li) or computed-torque (no "
        "adaptation)")
    fv: Gains = key([20.0, 4.0], "velocity gains of joints 1 and 2", length=2)
    lambda_p: Gains = key([100.0, 40.0], "position gains of the sliding variable", "1/s",
                          length=2)
    adaptation_gain: Gains = key([2.0, 0.2, 0.2], "adaptation gains of beta_1..3", length=3)
    beta0: Gains = key([3.162, 0.12, 0.18], "the law's initial estimate of beta_1..3",
                       "kg m^2", length=3)
    lambda_tn: Gains = key([1.2, 0.6], "transition law gains", length=2)
    sign_boundary_rad_s: Float = key(0.0, "boundary layer of the transition law's sgn(e_vn) "
                                     "(0: the pure sign)", "rad/s", ge=0.0, le=10.0)
    impact_threshold_N: Float = key(3.0, "the read normal force that marks the first impact",
                                    "N", gt=0.0)
    transition_depth_m: Float = key(0.002, "after the impact the trajectory holds the tip "
                                    "this far inside the located surface", "m", ge=0.0,
                                    le=0.02)
    stable_contact_N: Float = key(2.0, "stable contact: the read force stays above this ...",
                                  "N", ge=0.0)
    stable_contact_s: Float = key(0.04, "... for this long", "s", ge=0.0, le=10.0)
    force_integral_gain: Float = key(0.05, "force integral gain beta_f of the hybrid law "
                                     "(not given in the thesis)", ge=0.0)
    xi0: Float = key(0.0, "initial estimate of the tangential force ratio xi", ge=0.0,
                     le=5.0)
    gamma_f: Float = key(0.1, "adaptation gain of xi", ge=0.0)
    adapt_xi: Bool = key(True, "whether xi is adapted")
    tangential_model: Literal["against", "along"] = key(
        "against", "the servo's model of the tangential force: against travel (friction, "
        "finishing mode 2) or along it (finishing mode 1)")
    joint_limits_rad: list[Annotated[list[Float], Field(min_length=2, max_length=2)]] = key(
        [[-3.0, 3.0], [-2.9, 2.9]], "joint limit switches [low, high] of joints 1 and 2",
        "rad", length=2)
    saturation_trip_s: Float = key(0.5, "a torque command over plant.motor.torque_limit "
                                   "held this long trips the safe stop (docs/faults.md)",
                                   "s", gt=0.0, le=10.0)
    safe_stop_hold_s: Float = key(0.1, "after any trip the servo holds zero torque this "
                                  "long, then the run ends", "s", ge=0.0, le=10.0)
    stale_field_s: Float = key(0.02, "a force field older than this at a tick is counted "
                               "as a stale read", "s", gt=0.0, le=10.0)
    velocity_lsb_rad_s: Float = key(0.001, "resolution of the resolver-to-digital velocity "
                                    "output", "rad/s", ge=0.0, le=1.0)
    law_params: FreeTable = key({}, "a plug-in law's own parameters (its Params), checked "
                                "at start-up")


class ForceDsp(_Table):
    """[force_dsp]: the force-sensor DSP."""

    rate_hz: Float = key(2000.0, "force sampling rate", "Hz", ge=1.0, le=20000.0)
    sync_with_servo: Bool = key(False, "mode 1: sample at the servo tick (the host triggers "
                                "each sample)")
    filter: Annotated[Str, _plugin_name("force_dsp")] = key(
        "none", "none, block (mode 3: publish the average of each block) or the import path "
        "'module.path:Name' of a ForceFilter (docs/plugins.md)",
        schema={"pattern": _PLUGIN_PATTERN})
    block_length: Int = key(8, "samples per block (filter = block)", ge=1, le=1024)
    compute_time_s: Float = key(3.0e-5, "time from a sample to its record", "s", ge=0.0,
                                le=0.01)
    bias_samples: Int = key(32, "unloaded samples averaged at start-up for the bias and "
                            "tool-weight offset", ge=1, le=100000)
    phase_s: Float = key(0.0, "time of the first sample after t = 0 (the force clock's "
                         "phase to the servo's)", "s", ge=0.0, le=1.0)
    safety_limit_N: Float = key(180.0, "force magnitude above which a sample is flagged as "
                                "over the sensor's safety limit", "N", gt=0.0)
    filter_params: FreeTable = key({}, "a plug-in filter's own parameters (its Params), "
                                   "checked at start-up")


class Host(_Table):
    """[host]: the host CPU (planner, forwarding, filters, executive)."""

    poll_period_s: Float = key(1.0e-4, "how often the host polls the force DSP's board",
                               "s", ge=1e-6, le=0.1)
    forward_time_s: Float = key(2.0e-5, "time the host takes to forward a force record",
                                "s", ge=0.0, le=0.1)
    filter: Annotated[Str, _plugin_name("host")] = key(
        "variable", "none, sliding (mode 4: n-sample moving average), variable (mode 5: the "
        "window drops to 1 at contact and grows back) or the import path "
        "'module.path:Name' of a ForceFilter (docs/plugins.md)",
        schema={"pattern": _PLUGIN_PATTERN})
    filter_length: Int = key(8, "n, the filter's window", ge=1, le=1024)
    contact_threshold_N: Float = key(3.0, "force whose crossing resets the variable filter's "
                                     "window", "N", gt=0.0)
    filter_params: FreeTable = key({}, "a plug-in filter's own parameters (its Params), "
                                   "checked at start-up")


# ---------------------------------------------------------------- studies and the bench


class Impact(_Table):
    """[impact]: the free-impact study (thesis 5.3.1)."""

    contact_y_m: Float = key(0.0, "height on the true wall where the tip lands", "m")
    cut_distance_m: Float = key(5.0e-4, "torques are cut this far (along the approach) "
                                "before the wall", "m", gt=0.0, le=0.05)
    window_s: Float = key(0.05, "how long after first touch the impact and any rebound are "
                          "watched", "s", gt=0.0, le=10.0)
    friction_coefficient: Float = key(0.05, "Coulomb coefficient of the wall in the study "
                                      "(0 would zero the tangential impulse)", ge=0.0, le=2.0)
    speeds_mps: list[Annotated[Float, Field(gt=0.0, le=2.0)]] = key(
        [0.1, 0.2, 0.3], "approach speeds studied", "m/s", min_length=1)
    angles_deg: list[Annotated[Float, Field(gt=0.0, le=90.0)]] = key(
        [30.0, 45.0, 60.0, 90.0], "approach angles to the wall studied", "deg", min_length=1)
    elbows: list[Literal["down", "up"]] = key(["up", "down"], "elbow postures studied",
                                              min_length=1)


class Run(_Table):
    """[run]: one run of the rig."""

    seed: Int = key(1, "seed of every random draw of the run", ge=0, le=2**63 - 1)
    experiment: Str = key("wall-transition", "the experiment's name (set by "
                          "config/experiments)")
    clock: Literal["inline", "virtual", "wall"] = key(
        "virtual", "virtual (four processes in lock-step), inline (one process) or wall "
        "(four processes in real time)")
    duration_s: Float = key(0.0, "stop after this much rig time (0: the whole planned "
                            "table)", "s", ge=0.0)
    # below the 60 s a processor waits for a peer (shared.process.WAIT_S), which would
    # otherwise give up first and be blamed for the hang
    watchdog_s: Float = key(10.0, "the launcher declares a processor hung when its "
                            "heartbeat stands still this long", "s", gt=0.0, le=50.0)
    dsp_watchdog_s: Float = key(1.0, "the host e-stops the servo when a DSP's heartbeat "
                                "stands still this long", "s", gt=0.0, le=50.0)


class WallClock(_Table):
    """[wall]: the wall clock (run.clock = "wall"), real time on CLOCK_MONOTONIC."""

    plant_chunk_s: Float = key(5.0e-4, "rig time the plant integrates per wake-up (a whole "
                               "number of plant steps)", "s", ge=1e-6, le=0.1)
    spin_s: Float = key(2.0e-5, "a process sleeps until this close to a deadline, then "
                        "spins", "s", ge=0.0, le=0.01)
    start_delay_s: Float = key(0.05, "time from every process ready to t = 0", "s", ge=0.0,
                               le=10.0)
    stall_threshold_s: Float = key(1.0e-3, "a wake-up later than this is part of a stall "
                                   "(summary.json's stalls: a processor that got no core "
                                   "when it was due)", "s", gt=0.0, le=1.0)
    realtime_priority: Int = key(10, "the processors run SCHED_FIFO at this priority where "
                                 "the user may (1-99; 0: the normal policy at nice -10 only)",
                                 ge=0, le=99)


class Inject(_Table):
    """[inject]: fault injection (shared/inject.py; `rig run --inject` adds to it)."""

    events: Annotated[list[Str], AfterValidator(_injections)] = key(
        [], "faults as PROCESS:ACTION@T, e.g. force_dsp:kill@4.1 (empty: nothing broken)")


class RigConfig(_Table):
    """A whole rig config: every parameter of the emulated hardware and its studies."""

    plant: Plant = Field(default_factory=Plant)
    task: Task = Field(default_factory=Task)
    mode: Mode = Field(default_factory=Mode)
    servo: Servo = Field(default_factory=Servo)
    force_dsp: ForceDsp = Field(default_factory=ForceDsp)
    host: Host = Field(default_factory=Host)
    impact: Impact = Field(default_factory=Impact)
    run: Run = Field(default_factory=Run)
    wall: WallClock = Field(default_factory=WallClock)
    inject: Inject = Field(default_factory=Inject)

    @model_validator(mode="after")
    def _check_together(self, info: ValidationInfo) -> RigConfig:
        """Values each in range that cannot work together: caught here, by name, rather
        than as a fault (or a silently different run) once the processes are up. Skipped
        for one layer of a config (a file or --set), which later layers may complete."""
        if info.context and info.context.get("layer"):
            return self
        limits = self.servo.joint_limits_rad
        for j, (lo, hi) in enumerate(limits):
            if not lo < hi:
                raise ValueError(f"servo.joint_limits_rad[{j}]: the lower limit {lo} must "
                                 f"be below the upper {hi}")
        task, surface = self.task, self.plant.contact.surface
        if task.kind == "free-motion-1":
            for name in ("home_rad", "target_rad"):
                for j, q in enumerate(getattr(task.free1, name)):
                    lo, hi = limits[j]
                    if not lo < q < hi:
                        raise ValueError(
                            f"task.free1.{name}[{j}] = {q} rad is past joint {j + 1}'s "
                            f"limit switches (servo.joint_limits_rad[{j}] = [{lo}, {hi}])")
        # the planner follows plant.contact.surface: without it a cylinder task is a wall run
        if task.kind == "cylinder" and surface != "cylinder":
            raise ValueError("task.kind = 'cylinder' needs plant.contact.surface = "
                             f"'cylinder' (the plan follows that surface), got {surface!r}")
        if "cylinder" in (task.kind, surface):
            c, r = self.plant.cylinder.center_m, self.plant.cylinder.radius_m
            if math.hypot(c[0], c[1]) <= r:
                raise ValueError(f"plant.cylinder: the cylinder (centre {c} m, radius {r} m) "
                                 "encloses the arm's base axis; the robot works outside it")
        if task.kind in ("wall", "cylinder"):
            # A-B holds the preload ramp and then the pressing: with one tick the second
            # part would last zero ticks and the planner's quintic would divide by zero
            group = "cylinder" if surface == "cylinder" else "wall"
            g = getattr(task, group)
            scale = 1.0 if task.speed == "low" else g.high_speed_time_scale
            t_ab, period = g.segment_times_s[2] * scale, self.servo.period_s
            if t_ab < 2 * period:
                raise ValueError(
                    f"task.{group}.segment_times_s[2]: the contact segment A-B lasts "
                    f"{t_ab:g} s at {task.speed} speed, under two servo periods "
                    f"({2 * period:g} s)")
        if np.linalg.cond(np.array(self.plant.sensor.calibration)) > 1e12:
            raise ValueError("plant.sensor.calibration: the matrix is singular (the plant "
                             "inverts it to turn the wrench into gauge volts)")
        return self
