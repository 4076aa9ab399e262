"""Start values that put each model FMU in motion (non-trivial trajectories) for the
tool-agreement tests: released link, deflected arm, loaded joint."""

EXCITE: dict[str, dict[str, float | int]] = {
    "ExoskeletonPlant": {"M_payload": 0.5, "init_mode": 0, "theta_m": 0.0, "theta_p": 0.4},
    "VSM": {"vsm_type": 2, "theta_in": 0.3, "theta_out": -0.1},
    "HumanArm": {"theta_2": 0.5, "tau_h": 0.3},
    "MagneticVSAJoint": {"theta": 0.05, "tau_m": 2.0},
}
