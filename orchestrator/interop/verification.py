"""The model-verification experiments of thesis section 3.2.3 (Fig. 3.8).

Free vibrations: the exoskeleton is held, its forearm moved to an angle and released; the
worm gear holds the motor side (self-locking), so the link oscillates on the VSM spring
under gravity.  Motor input: a constant current step into the motor, u = 0.25 A with
M = 0 kg and u = 1 A with M = 1.1 kg.  The release angle and the durations are not given
in the thesis (Fig. 3.8 only shows them); the values below are assumptions chosen to show
the same behaviour.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from fmpy import read_model_description

from orchestrator.common import results
from orchestrator.common.paths import fmu_path
from orchestrator.interop.fmpy_run import Run, run_fmpy
from orchestrator.scenarios.metrics import oscillation_frequency

PLANT = "ExoskeletonPlant"
OUTPUTS = ("theta_p", "omega_p", "theta_m", "omega_m", "theta_d", "tau_vsm", "k_vsm")

# Assumption (not in the thesis): release angle of the free-vibration tests.
RELEASE_ANGLE = 0.4  # rad


@dataclass(frozen=True)
class Experiment:
    name: str
    title: str
    stop_time: float
    start_values: dict[str, Any] = field(default_factory=dict)
    inputs: tuple[tuple[float, dict[str, float]], ...] = ()


EXPERIMENTS: tuple[Experiment, ...] = (
    # motor side at rest (theta_m = 0, held by the worm gear), link released at an angle
    Experiment("free_vibration_M0", "Free vibrations, M = 0 kg", 3.0,
               {"M_payload": 0.0, "init_mode": 0, "theta_m": 0.0, "theta_p": RELEASE_ANGLE}),
    Experiment("free_vibration_M1.1", "Free vibrations, M = 1.1 kg", 3.0,
               {"M_payload": 1.1, "init_mode": 0, "theta_m": 0.0, "theta_p": RELEASE_ANGLE}),
    # from rest at theta_p = 0 with an unloaded VSM, a current step at t = 0
    Experiment("motor_input_M0_0.25A", "Motor input u = 0.25 A, M = 0 kg", 0.6,
               {"M_payload": 0.0, "input_mode": 1, "init_mode": 1},
               ((0.0, {"i_cmd": 0.25}),)),
    Experiment("motor_input_M1.1_1A", "Motor input u = 1 A, M = 1.1 kg", 0.6,
               {"M_payload": 1.1, "input_mode": 1, "init_mode": 1},
               ((0.0, {"i_cmd": 1.0}),)),
)


def linear_free_vibration_frequency(fmu: Path, payload: float) -> float:
    """Undamped natural frequency (Hz) of the link on the VSM with the motor side locked.

    Linearising Eq. 3.14 about theta_p = 0 with theta_m fixed (self-locking worm gear):
    (J_p + M l_M^2) theta_p'' = -(k_vsm(0) + (m_p l_p + M l_M) g) theta_p.
    Parameter values are read from the FMU's own model description, so this follows
    whatever defaults the FMU carries.
    """
    md = read_model_description(str(fmu))
    start = {v.name: float(v.start) for v in md.modelVariables
             if v.start is not None and v.type == "Real"}
    k0 = start["poly_c1"]  # Eq. 3.11 at theta_d = 0
    inertia = start["J_p"] + payload * start["l_M"] ** 2
    k = k0 + (start["m_p"] * start["l_p"] + payload * start["l_M"]) * start["g"]
    return float(np.sqrt(k / inertia) / (2.0 * np.pi))


def run_all(out_dir: Path, fmi_version: str = "2") -> dict[str, float]:
    """Run every experiment as Model Exchange (CVode) and as Co-Simulation, write the
    time series, metrics.json and a figure; return the metrics."""
    
    out_dir.mkdir(parents=True, exist_ok=True)
    fmu = fmu_path(PLANT, fmi_version)
    checksum = results.sha256_file(fmu)
    metrics: dict[str, float] = {}
    curves: dict[str, dict[str, np.ndarray]] = {}
    for exp in EXPERIMENTS:
        curves[exp.name] = {}
        for fmi_type in ("ModelExchange", "CoSimulation"):
            run = Run(model=PLANT, stop_time=exp.stop_time, start_values=exp.start_values,
                      outputs=OUTPUTS, fmi_version=fmi_version, fmi_type=fmi_type,
                      inputs=exp.inputs)
            res = run_fmpy(run, fmu)
            tag = "me" if fmi_type == "ModelExchange" else "cs"
            config = {"experiment": exp.name, "fmu": fmu.name, "fmu_sha256": checksum,
                      "fmi_type": fmi_type, "start_values": exp.start_values,
                      "inputs": exp.inputs, "stop_time": exp.stop_time,
                      "tools": results.tool_versions()}
            results.write_timeseries(out_dir, f"{exp.name}_{tag}",
                                     results.table_from_result(res), config)
            curves[exp.name][tag] = res
        me, cs = curves[exp.name]["me"], curves[exp.name]["cs"]
        metrics[f"{exp.name}.theta_p_final"] = float(me["theta_p"][-1])
        metrics[f"{exp.name}.max_abs_diff_me_cs"] = float(
            np.max(np.abs(np.interp(me["time"], cs["time"], cs["theta_p"]) - me["theta_p"])))
        if exp.name.startswith("free_vibration"):
            payload = float(exp.start_values["M_payload"])
            metrics[f"{exp.name}.frequency_hz"] = oscillation_frequency(me["time"], me["theta_p"])
            metrics[f"{exp.name}.frequency_linear_hz"] = linear_free_vibration_frequency(
                fmu, payload)
    config = {"fmu": fmu.name, "fmu_sha256": checksum, "tools": results.tool_versions(),
              "experiments": [e.name for e in EXPERIMENTS]}
    results.write_metrics(out_dir, metrics, config)
    plot_section_3_2_3(out_dir / "section_3_2_3.png",
                        [(e.title, curves[e.name]) for e in EXPERIMENTS])
    return metrics


def plot_section_3_2_3(path: Path, panels: Sequence[tuple[str, Mapping[str, np.ndarray]]]) -> Path:
    """The four verification experiments (thesis Fig. 3.8): link angle over time, Model
    Exchange (CVode) and Co-Simulation (embedded Dormand-Prince) overlaid, each solver in the
    same colour in every panel."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True)
    for ax, (title, runs) in zip(axes.flat, panels, strict=False):
        if "me" in runs:
            ax.plot(runs["me"]["time"], runs["me"]["theta_p"], color="tab:blue",
                    label="Model Exchange (CVode)")
        if "cs" in runs:
            ax.plot(runs["cs"]["time"], runs["cs"]["theta_p"], "--", color="tab:orange",
                    label="Co-Simulation (DOPRI5)")
        ax.set_title(title)
        ax.set_xlabel("time [s]")
        ax.set_ylabel(r"$\theta_p$ [rad]")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.suptitle("ExoskeletonPlant FMU: model verification experiments (thesis section 3.2.3)")
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
