"""Test-side wrapper of the control library: firmware/control compiled for the host by
orchestrator.common.control_lib.build_control_library (the flags of
docs/architecture.md, contract 3 plus -fPIC -shared) with a layout shim, and loaded through
ctypes.

The ctypes mirrors of the C structs below are checked field by field against offsetof/sizeof of
the real structs (a generated shim compiled with the library), so a layout drift fails loudly.
"""

from __future__ import annotations

import ctypes as C
import os
from functools import cache
from pathlib import Path

from orchestrator.common import control_lib as fb

REPO = Path(__file__).resolve().parent.parent
CONTROL = REPO / "firmware" / "control"
OUT = REPO / "build" / "test-control"
CFLAGS = fb.HOST_CFLAGS

f32 = C.c_float
i32 = C.c_int32
u32 = C.c_uint32


def sources() -> list[Path]:
    return fb.control_sources()


class ExoParams(C.Structure):
    _fields_ = [
        ("ts", f32), ("input_units", i32), ("low_level", i32), ("high_level", i32),
        ("estimator", i32), ("tau_act_source", i32), ("gainset_id", i32), ("admittance_method", i32),
        ("arm_gain", f32), ("arm_offset", f32), ("motor_gain", f32), ("motor_offset", f32),
        ("loadcell_gain", f32), ("loadcell_offset", f32), ("arm_ewma_alpha", f32),
        ("arm_avg_window", i32), ("motor_avg_window", i32), ("arm_raw_min", f32),
        ("arm_raw_max", f32), ("loadcell_raw_abs_max", f32),
        ("n_gear", f32), ("eta_g", f32), ("k_t", f32), ("vsm_c3", f32), ("vsm_c2", f32),
        ("vsm_c1", f32), ("vsm_c0", f32), ("J_p", f32), ("B_link", f32), ("J_tot", f32),
        ("B_motor", f32),
        ("payload_gain", f32), ("payload_sin_min", f32), ("tau_pay_init", f32),
        ("M_a", f32), ("B_a", f32), ("G_a", f32), ("advantage", f32), ("tau_pay_hand", f32),
        ("M_a_min", f32), ("M_a_max", f32), ("G_a_min", f32), ("G_a_max", f32), ("tau_arm", f32),
        ("lqri_K", f32 * 5), ("lqri_G_p", f32), ("lqri_k_L", f32),
        ("ekf_q", f32 * 6), ("ekf_r", f32 * 2), ("ekf_p0", f32 * 6), ("ekf_k0", f32),
        ("ekf_tau_pay_max", f32), ("ekf_k_min", f32), ("ekf_k_max", f32),
        ("I_max", f32), ("duty_offset", f32), ("pwm_full_scale", f32), ("duty_clamp", f32),
        ("theta_p_min", f32), ("theta_p_max", f32), ("theta_d_max", f32), ("tau_act_max", f32),
        ("omega_p_max", f32), ("omega_m_max", f32), ("gain_update_every", i32),
        ("ff_stiffness", i32),
    ]


class ExoInputs(C.Structure):
    _fields_ = [("arm_encoder_raw", f32), ("motor_encoder_raw", f32), ("loadcell_raw", f32),
                ("theta_p", f32), ("theta_m", f32), ("tau_act", f32), ("theta_ref_ext", f32)]


class ExoOutputs(C.Structure):
    _fields_ = [
        ("duty", f32), ("duty_counts", i32), ("dir", i32), ("enable", i32), ("i_cmd", f32),
        ("u", f32), ("theta_ref", f32), ("omega_ref", f32), ("theta_p", f32), ("omega_p", f32),
        ("theta_m", f32), ("omega_m", f32), ("theta_d", f32), ("tau_vsm", f32), ("k_vsm", f32),
        ("tau_act", f32), ("tau_adm", f32), ("tau_pay_hat", f32), ("k_sched", f32),
        ("K", f32 * 5), ("F", f32), ("M_a", f32), ("B_a", f32), ("G_a", f32), ("ekf_x", f32 * 6),
        ("faults", u32), ("status", u32),
    ]


class Ewma(C.Structure):
    _fields_ = [("alpha", f32), ("y", f32), ("initialised", i32)]


class AvgDiff(C.Structure):
    _fields_ = [("window", i32), ("initialised", i32), ("avg", f32 * 16)]


class Calibration(C.Structure):
    _fields_ = [("gain", f32), ("offset", f32)]


class VsmParams(C.Structure):
    _fields_ = [("c3", f32), ("c2", f32), ("c1", f32), ("c0", f32)]


class PayloadInc(C.Structure):
    _fields_ = [("tau_pay", f32)]


class AdmState(C.Structure):
    _fields_ = [("theta", f32), ("omega", f32), ("tau_prev", f32), ("method", i32)]


class LqriState(C.Structure):
    _fields_ = [("integral", f32), ("e_prev", f32), ("started", i32)]


class EkfParams(C.Structure):
    _fields_ = [("J_p", f32), ("B_link", f32), ("J_tot", f32), ("B_motor", f32), ("n_gear", f32),
                ("beta", f32), ("k_t", f32), ("q", f32 * 6), ("r", f32 * 2),
                ("tau_pay_max", f32), ("k_min", f32), ("k_max", f32)]


class EkfState(C.Structure):
    _fields_ = [("x", f32 * 6), ("P", f32 * 36)]


class OutputParams(C.Structure):
    _fields_ = [("I_max", f32), ("duty_offset", f32), ("full_scale", f32), ("duty_clamp", f32)]


class OutputCommand(C.Structure):
    _fields_ = [("i_cmd", f32), ("i_duty", f32), ("duty", f32), ("duty_counts", i32), ("dir", i32),
                ("enable", i32), ("saturated", i32)]


class Coupler(C.Structure):
    _fields_ = [("n_poles", f32), ("tau_max_A", f32), ("gap_A", f32), ("delta_max", f32),
                ("r_sigma", f32), ("a", f32), ("b", f32), ("c", f32), ("d", f32)]


class Elastic(C.Structure):
    _fields_ = [("K", f32), ("psi", f32), ("dK_dsigma", f32), ("phi_bar", f32)]


class EspParams(C.Structure):
    _fields_ = [("M", f32), ("B", f32), ("mgl", f32), ("K_p", f32), ("gamma_link", f32),
                ("gamma_motor", f32)]


class EspResult(C.Structure):
    _fields_ = [("tau_m", f32), ("eta", f32), ("deta", f32), ("phi2", f32), ("psi1", f32),
                ("psi2", f32), ("K_D", f32), ("D", f32), ("saturated", i32)]


class Signals(C.Structure):
    _fields_ = [("q", f32), ("dq", f32), ("theta", f32), ("dtheta", f32), ("sigma", f32),
                ("dsigma", f32), ("q_d", f32), ("dq_d", f32), ("ddq_d", f32)]


class EspiParams(C.Structure):
    _fields_ = [("M", f32), ("B", f32), ("mgl", f32), ("K_P", f32), ("K_D", f32), ("D_eta", f32)]


class EspiResult(C.Structure):
    _fields_ = [("tau_m", f32), ("eta", f32), ("deta", f32), ("K_e", f32)]


class StiffnessParams(C.Structure):
    _fields_ = [("B_sigma", f32), ("T", f32), ("gamma_sigma", f32)]


class VsamcParams(C.Structure):
    _fields_ = [
        ("ts", f32), ("mode", i32), ("traj_mode", i32), ("stiffness_control", i32),
        ("n_poles", f32), ("tau_max_A", f32), ("gap_A", f32), ("delta_max", f32), ("r_sigma", f32),
        ("mag_a", f32), ("mag_b", f32), ("mag_c", f32), ("mag_d", f32),
        ("M", f32), ("B", f32), ("mgl", f32), ("K_p", f32), ("gamma_link", f32),
        ("gamma_motor", f32), ("K_P_imp", f32), ("K_D_imp", f32), ("D_eta", f32),
        ("B_sigma", f32), ("T_sigma", f32), ("gamma_sigma", f32),
        ("traj_t0", f32), ("traj_T", f32), ("traj_q0", f32), ("traj_q1", f32),
        ("tau_m_max", f32), ("tau_sigma_max", f32),
    ]


class VsamcInputs(C.Structure):
    _fields_ = [("q", f32), ("dq", f32), ("theta", f32), ("dtheta", f32), ("sigma", f32),
                ("dsigma", f32), ("q_d", f32), ("dq_d", f32), ("ddq_d", f32), ("S_d", f32)]


class VsamcOutputs(C.Structure):
    _fields_ = [("tau_m", f32), ("tau_sigma", f32), ("enable", i32), ("q_d", f32), ("dq_d", f32),
                ("ddq_d", f32), ("eta", f32), ("deta", f32), ("phi", f32), ("phi2", f32),
                ("stiffness", f32), ("K_D", f32), ("D", f32), ("sigma_d", f32), ("faults", u32),
                ("status", u32)]


# ctypes class -> C type name, checked against the real layout
MIRRORS: dict[type[C.Structure], str] = {
    ExoParams: "exo_params", ExoInputs: "exo_inputs", ExoOutputs: "exo_outputs",
    Ewma: "sensors_ewma", AvgDiff: "sensors_avgdiff", Calibration: "sensors_calibration",
    VsmParams: "vsmctl_params", PayloadInc: "payload_incremental", AdmState: "admittance_state",
    LqriState: "lqri_state", EkfParams: "ekf_params", EkfState: "ekf_state",
    OutputParams: "output_params", OutputCommand: "output_command", Coupler: "vsamc_coupler",
    Elastic: "vsamc_elastic", EspParams: "vsamc_esp_params", EspResult: "vsamc_esp_result",
    Signals: "vsamc_signals", EspiParams: "vsamc_espi_params", EspiResult: "vsamc_espi_result",
    StiffnessParams: "vsamc_stiffness_params", VsamcParams: "vsamc_params",
    VsamcInputs: "vsamc_inputs", VsamcOutputs: "vsamc_outputs",
}
HEADERS = ["exo_controller.h", "vsamc_controller.h", "vsamc.h", "output_stage.h", "ekf.h",
           "admittance.h", "lqri.h", "gainsched.h", "gainsets.h", "payload.h", "vsmctl.h",
           "sensors.h", "safety.h"]


def _layout_entries() -> list[tuple[str, str | None]]:
    entries: list[tuple[str, str | None]] = []
    for cls, cname in MIRRORS.items():
        entries.append((cname, None))
        entries += [(cname, f[0]) for f in cls._fields_]
    return entries


def _shim_source() -> str:
    lines = ["#include <stddef.h>"] + [f'#include "{h}"' for h in HEADERS]
    rows = []
    for cname, field in _layout_entries():
        rows.append(f"sizeof({cname})" if field is None else f"offsetof({cname}, {field})")
    lines.append("size_t ctltest_layout(int i) {")
    lines.append(f"    static const size_t t[{len(rows)}] = {{")
    lines += [f"        {r}," for r in rows]
    lines += ["    };", f"    return (i >= 0 && i < {len(rows)}) ? t[i] : (size_t)-1;", "}"]
    lines.append("size_t ctltest_sizeof_exo_state(void) { return sizeof(exo_state); }")
    lines.append("size_t ctltest_sizeof_vsamc_state(void) { return sizeof(vsamc_ctl_state); }")
    return "\n".join(lines) + "\n"


def compiler() -> str:
    return fb.compiler()


@cache
def build() -> Path:
    """Generates the gain-set headers and compiles the library with the layout shim (one host
    build helper: orchestrator.common.control_lib.build_control_library); returns the .so path."""
    OUT.mkdir(parents=True, exist_ok=True)
    shim = OUT / "layout_shim.c"
    text = _shim_source()
    if not shim.exists() or shim.read_text() != text:
        tmp = shim.with_suffix(f".{os.getpid()}.tmp")
        tmp.write_text(text)
        tmp.replace(shim)
    return fb.build_control_library([shim], out_dir=OUT)


def _sig(lib: C.CDLL, name: str, restype, *argtypes) -> None:
    fn = getattr(lib, name)
    fn.restype = restype
    fn.argtypes = list(argtypes)


P = C.POINTER
F = f32


@cache
def load() -> C.CDLL:
    lib = C.CDLL(str(build()))
    _sig(lib, "ctltest_layout", C.c_size_t, C.c_int)
    _sig(lib, "ctltest_sizeof_exo_state", C.c_size_t)
    _sig(lib, "ctltest_sizeof_vsamc_state", C.c_size_t)
    _sig(lib, "sensors_apply_calibration", F, P(Calibration), F)
    _sig(lib, "sensors_init_ewma", None, P(Ewma), F)
    _sig(lib, "sensors_update_ewma", F, P(Ewma), F)
    _sig(lib, "sensors_init_avgdiff", None, P(AvgDiff), i32)
    _sig(lib, "sensors_update_avgdiff", F, P(AvgDiff), F, F, P(F))
    _sig(lib, "vsmctl_compute_deflection", F, F, F, F)
    _sig(lib, "vsmctl_eval_torque", F, P(VsmParams), F)
    _sig(lib, "vsmctl_eval_stiffness", F, P(VsmParams), F)
    _sig(lib, "payload_estimate_static", F, F, F, F, F, P(i32))
    _sig(lib, "payload_init_incremental", None, P(PayloadInc), F)
    _sig(lib, "payload_update_incremental", F, P(PayloadInc), F, F, F)
    _sig(lib, "payload_update_incremental_bounded", F, P(PayloadInc), F, F, F, F, F, P(i32))
    _sig(lib, "gainsets_find", C.c_void_p, i32)
    _sig(lib, "gainsets_count", i32)
    _sig(lib, "gainsched_eval_gains", i32, C.c_void_p, F, F, P(F))
    _sig(lib, "gainsched_compute_feedforward", F, P(F), F, F, F, F, F)
    _sig(lib, "gainsched_compute_control", F, P(F), P(F), F, F)
    _sig(lib, "lqri_init", None, P(LqriState))
    _sig(lib, "lqri_compute_feedforward", F, P(F), F, F, F, F, F)
    _sig(lib, "lqri_step", F, P(LqriState), P(F), F, P(F), F, F)
    _sig(lib, "admittance_init", None, P(AdmState), i32, F, F)
    _sig(lib, "admittance_step", F, P(AdmState), F, F, F, F, F)
    _sig(lib, "admittance_adapt_params", None, F, F, F, F, F, F, F, P(F), P(F))
    _sig(lib, "admittance_modify_interaction", F, F, F, F, F, F)
    _sig(lib, "admittance_estimate_interaction", F, F, F, F)
    _sig(lib, "ekf_init", None, P(EkfState), P(F), P(F))
    _sig(lib, "ekf_predict", None, P(EkfState), P(EkfParams), F, F, F)
    _sig(lib, "ekf_update", i32, P(EkfState), P(EkfParams), F, F)
    _sig(lib, "ekf_check_health", i32, P(EkfState))
    _sig(lib, "output_map_current", None, P(OutputParams), F, i32, P(OutputCommand))
    _sig(lib, "output_set_safe", None, P(OutputParams), P(OutputCommand))
    _sig(lib, "vsamc_eval_elastic", None, P(Coupler), F, F, P(Elastic))
    _sig(lib, "vsamc_eval_stiffness0", F, P(Coupler), F)
    _sig(lib, "vsamc_invert_elastic", i32, P(Coupler), F, F, P(F))
    _sig(lib, "vsamc_compute_esp", None, P(Coupler), P(EspParams), P(Signals), P(EspResult))
    _sig(lib, "vsamc_compute_espi", None, P(Coupler), P(EspiParams), P(Signals), P(EspiResult))
    _sig(lib, "vsamc_compute_stiffness_pd", F, P(Coupler), P(StiffnessParams), F, F, F, P(F),
         P(i32))
    _sig(lib, "vsamc_eval_quintic", None, F, F, F, F, F, P(F), P(F), P(F))
    _sig(lib, "exo_params_set_defaults", None, P(ExoParams))
    _sig(lib, "exo_params_set_preset", i32, P(ExoParams), i32)
    _sig(lib, "exo_params_validate", i32, P(ExoParams))
    _sig(lib, "exo_params_describe", C.c_char_p, i32)
    _sig(lib, "exo_controller_init", None, C.c_void_p, P(ExoParams))
    _sig(lib, "exo_controller_step", None, C.c_void_p, P(ExoParams), P(ExoInputs), P(ExoOutputs))
    _sig(lib, "vsamc_params_set_defaults", None, P(VsamcParams))
    _sig(lib, "vsamc_params_validate", i32, P(VsamcParams))
    _sig(lib, "vsamc_params_describe", C.c_char_p, i32)
    _sig(lib, "vsamc_controller_init", None, C.c_void_p, P(VsamcParams))
    _sig(lib, "vsamc_controller_step", None, C.c_void_p, P(VsamcParams), P(VsamcInputs),
         P(VsamcOutputs))
    return lib


def layout_mismatches() -> list[str]:
    lib = load()
    bad = []
    for i, (cname, field) in enumerate(_layout_entries()):
        cls = next(k for k, v in MIRRORS.items() if v == cname)
        got = lib.ctltest_layout(i)
        want = C.sizeof(cls) if field is None else getattr(cls, field).offset
        if got != want:
            bad.append(f"{cname}.{field or 'sizeof'}: C {got}, ctypes {want}")
    return bad


class Exo:
    """One exo_controller instance (state buffer sized by the C sizeof)."""

    def __init__(self, params: ExoParams) -> None:
        self.lib = load()
        self.params = params
        self.state = C.create_string_buffer(self.lib.ctltest_sizeof_exo_state())
        self.lib.exo_controller_init(self.state, C.byref(self.params))

    def step(self, inputs: ExoInputs) -> ExoOutputs:
        out = ExoOutputs()
        self.lib.exo_controller_step(self.state, C.byref(self.params), C.byref(inputs),
                                     C.byref(out))
        return out


class Vsamc:
    def __init__(self, params: VsamcParams) -> None:
        self.lib = load()
        self.params = params
        self.state = C.create_string_buffer(self.lib.ctltest_sizeof_vsamc_state())
        self.lib.vsamc_controller_init(self.state, C.byref(self.params))

    def step(self, inputs: VsamcInputs) -> VsamcOutputs:
        out = VsamcOutputs()
        self.lib.vsamc_controller_step(self.state, C.byref(self.params), C.byref(inputs),
                                       C.byref(out))
        return out


def exo_params(preset: int | None = None) -> ExoParams:
    p = ExoParams()
    if preset is None:
        load().exo_params_set_defaults(C.byref(p))
    else:
        assert load().exo_params_set_preset(C.byref(p), preset) == 0
    return p


def vsamc_params() -> VsamcParams:
    p = VsamcParams()
    load().vsamc_params_set_defaults(C.byref(p))
    return p


def farr(values) -> C.Array:
    vals = list(values)
    return (f32 * len(vals))(*vals)
