"""Controller FMUs and the runtime's support for sampled (discrete-time) models.

Part 1 builds a small sampled test model (a first-order discrete filter whose state lives in
the model memory) with the project's runtime and checks the sampling rules of
codegen/MANIFEST.md against the filter's closed-form response: samples at t0 + k Ts, DoStep
only with integer multiples of Ts, time events in Model Exchange, the model memory in the
FMU state.

Part 2 (below) tests the controller FMUs of firmware/controllers.
"""

from __future__ import annotations

import math
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from codegen.manifest import ManifestError, load_manifest
from tests.fmi_helpers import Instance, fmu_file, raw_do_step, raw_time_event
from tests.models import BuildTestFmus

# ---------------------------------------------------------------------------------------
# part 1: a sampled test model

FILTER_MANIFEST = """
[model]
name = "SampledFilter"
description = "Test model: y_k = a y_(k-1) + (1 - a) u(t_k), sampled every Ts"
sources = ["model.c"]
memory = { header = "filter_memory.h", type = "FilterMemory" }
sample_period = "Ts"
default_experiment = { start = 0.0, stop = 0.1, step = 1e-3 }

[[variables]]
name = "u"
type = "Real"
causality = "input"
variability = "continuous"
unit = "1"
start = 0.0
description = "Filter input, read at the sample instants"

[[variables]]
name = "y"
type = "Real"
causality = "output"
variability = "discrete"
unit = "1"
start = 0.0
description = "Filter output, held between samples"
dependencies = []

[[variables]]
name = "n_samples"
type = "Integer"
causality = "output"
variability = "discrete"
start = 0
description = "Samples run so far (counted in the model memory)"
dependencies = []

[[variables]]
name = "t_last"
type = "Real"
causality = "output"
variability = "discrete"
unit = "s"
start = -1.0
description = "Time of the last sample"
dependencies = []

[[variables]]
name = "a"
type = "Real"
causality = "parameter"
variability = "fixed"
unit = "1"
start = 0.9
min = 0.0
max = 1.0
description = "Filter pole"

[[variables]]
name = "Ts"
type = "Real"
causality = "parameter"
variability = "fixed"
unit = "s"
start = 1e-3
min = 1e-6
description = "Sample period"
"""

FILTER_HEADER = """#ifndef FILTER_MEMORY_H
#define FILTER_MEMORY_H
#include <stdint.h>
typedef struct { double y; int32_t n; double t_last; } FilterMemory;
#endif
"""

FILTER_C = """#include "model_vars.h"
#include "filter_memory.h"

void model_initialize(ModelData *m)
{
    FilterMemory *mem = (FilterMemory *)m->opaque;
    mem->y = 0.0;
    mem->n = 0;
    mem->t_last = -1.0;
}
int model_validate(const ModelData *m, char *msg, size_t len) { (void)m; (void)msg; (void)len; return 0; }
void model_evaluate(ModelData *m)
{
    const FilterMemory *mem = (const FilterMemory *)m->opaque;
    m->r[R_y] = mem->y;
    m->i[I_n_samples] = mem->n;
    m->r[R_t_last] = mem->t_last;
}
bool model_event_update(ModelData *m) { (void)m; return false; }
void model_sample(ModelData *m)
{
    FilterMemory *mem = (FilterMemory *)m->opaque;
    mem->y = m->r[R_a] * mem->y + (1.0 - m->r[R_a]) * m->r[R_u];
    mem->n++;
    mem->t_last = m->time;
}
"""


@pytest.fixture(scope="module")
def filter_fmus(build_test_fmus: BuildTestFmus) -> dict[str, str]:
    built = build_test_fmus("sampled", {"SampledFilter": {
        "manifest.toml": FILTER_MANIFEST, "filter_memory.h": FILTER_HEADER, "model.c": FILTER_C}})
    return {version: str(path) for version, path in built["SampledFilter"].items()}


def closed_form(k: np.ndarray, a: float, u: float = 1.0) -> np.ndarray:
    """y_k of y_k = a y_(k-1) + (1 - a) u from y_(-1) = 0: u (1 - a^(k + 1))."""
    return u * (1.0 - a ** (k + 1.0))


@pytest.fixture(params=["2", "3"])
def filter_slave(request: pytest.FixtureRequest,
                 filter_fmus: dict[str, str]) -> Iterator[Instance]:
    s = Instance(filter_fmus[request.param], request.param, "CS")
    yield s
    s.close()


def test_sampled_model_validates(filter_fmus: dict[str, str]) -> None:
    for path in filter_fmus.values():
        assert validate_fmu(path) == []


@pytest.mark.parametrize("n_per_step", [1, 3])
def test_cs_samples_at_t0_plus_k_ts(filter_slave: Instance, n_per_step: int) -> None:
    """DoStep(t, n Ts) runs the samples at t, ..., t + (n - 1) Ts with the input set before
    the call: after the j-th step the output is the closed form at k = n (j + 1) - 1."""
    a, ts, t0 = 0.8, 2e-3, 0.25
    s = filter_slave
    s.initialize(t0, a=a, Ts=ts)
    s.set(u=1.0)
    t = t0
    for j in range(10):
        s.step(t, n_per_step * ts)
        t = t0 + (j + 1) * n_per_step * ts
        k = n_per_step * (j + 1) - 1
        assert s.get("n_samples") == k + 1
        assert s.get("y") == pytest.approx(float(closed_form(np.array(k), a)), rel=1e-14)
        assert s.get("t_last") == pytest.approx(t0 + k * ts, abs=1e-12)
        assert s.get("time") == pytest.approx(t, abs=1e-12)


def test_cs_rejects_a_step_that_is_not_a_multiple(filter_slave: Instance) -> None:
    s = filter_slave
    s.initialize(0.0, Ts=1e-3)
    s.step(0.0, 2e-3)   # a multiple: fine
    for h in (1.5e-3, 1e-3 * (1 + 1e-7), 0.4e-3):
        with pytest.raises(FMICallException):
            s.step(2e-3, h)
    # the instance is still usable and a rounding-level deviation is accepted
    s.step(2e-3, 1e-3 * (1 + 1e-12))
    assert s.get("n_samples") == 3


def test_cs_rejection_message_names_ts_and_step(filter_fmus: dict[str, str]) -> None:
    s = Instance(filter_fmus["3"], "3", "CS")
    try:
        s.initialize(0.0, Ts=1e-3)
        with pytest.raises(FMICallException):
            s.step(0.0, 1.5e-3)
        text = " ".join(s.messages)
        assert "Ts = 0.001" in text and "0.0015" in text and "multiple" in text
    finally:
        s.close()


def test_cs_fmpy_simulate_matches_closed_form(filter_fmus: dict[str, str]) -> None:
    a = 0.9
    for path in filter_fmus.values():
        res = simulate_fmu(path, fmi_type="CoSimulation", stop_time=0.05, step_size=1e-3,
                           output_interval=1e-3, start_values={"a": a},
                           input=np.array([(0.0, 1.0)], dtype=[("time", float), ("u", float)]))
        # FMPy records the outputs after each DoStep(t_j, Ts): the sample at t_j
        k = np.arange(len(res) - 1)
        np.testing.assert_allclose(res["y"][1:], closed_form(k, a), rtol=1e-13)


def test_me_announces_sample_instants_as_time_events(filter_fmus: dict[str, str]) -> None:
    """FMPy's Model Exchange loop (Euler, step larger than Ts) stops at every time event."""
    a, ts = 0.7, 1e-3
    for path in filter_fmus.values():
        res = simulate_fmu(path, fmi_type="ModelExchange", solver="Euler", stop_time=0.02,
                           step_size=5e-3, output_interval=5e-3, record_events=True,
                           start_values={"a": a, "Ts": ts},
                           input=np.array([(0.0, 1.0)], dtype=[("time", float), ("u", float)]))
        assert len(res) > 20   # the events at the 1 ms instants are recorded
        last = {}
        for row in res:   # value after the last event at each time
            last[round(float(row["time"]), 9)] = (row["n_samples"], row["y"])
        for t, (n, y) in last.items():
            k = math.floor(t / ts + 1e-6)
            assert n == k + 1, (path, t)
            assert y == pytest.approx(float(closed_form(np.array(k), a)), rel=1e-12)


def accumulated_points(t0: float, h: float, n: int) -> list[float]:
    """The communication points t0, t0 + h, ... of an importer that accumulates t += h in
    double (n + 1 points)."""
    points, t = [t0], t0
    for _ in range(n):
        t += h
        points.append(t)
    return points


# the former tolerance 1e-9 Ts + 4 eps |t| rejected t += 1e-3 after 11,636 steps from t0 = 0
@pytest.mark.parametrize("t0", [0.0, 1e3])
def test_cs_accumulated_points_run_on_the_fmus_own_grid(filter_slave: Instance,
                                                        t0: float) -> None:
    """10^5 DoStep(t, Ts) at t += Ts: every step accepted, every sample run once, the last
    one at the FMU's own instant t0 + k Ts (not at the importer's drifted t)."""
    n, ts, a = 100_000, 1e-3, 0.999
    s = filter_slave
    s.initialize(t0, a=a, Ts=ts)
    s.set(u=1.0)
    points = accumulated_points(t0, ts, n)
    assert abs(points[-1] - (t0 + n * ts)) > 4.0 * np.finfo(float).eps * points[-1]
    step = raw_do_step(s)
    for t in points[:-1]:
        if step(t, ts):
            pytest.fail(f"DoStep({t!r}) rejected: {s.messages[-1:]}")
    assert s.get("n_samples") == n
    assert s.get("t_last") == t0 + (n - 1) * ts            # exactly the grid instant
    assert s.get("time") == points[-1]                     # the importer's time
    assert s.get("y") == pytest.approx(float(closed_form(np.array(n - 1), a)), rel=1e-9)


def test_cs_still_rejects_wrong_points(filter_slave: Instance) -> None:
    """After 10^5 accumulated steps a point half a period off, a skipped and a repeated sample
    are rejected (from t0 = 0 by the check against the FMU's time, with its message)."""
    ts = 1e-3
    s = filter_slave
    s.initialize(0.0, Ts=ts)
    step = raw_do_step(s)
    points = accumulated_points(0.0, ts, 100_000)
    for t in points[:-1]:
        assert step(t, ts) == 0
    t = points[-1]
    for wrong in (t + 0.5 * ts, t + ts, t - ts):
        assert step(wrong, ts) != 0
        assert "does not match the time" in s.messages[-1]
    assert step(t, ts) == 0 and s.get("n_samples") == 100_001   # still usable


def test_cs_sample_instant_check_rejects_wrong_points_late_in_time(
        filter_fmus: dict[str, str]) -> None:
    """From t0 = 2e6 s the FMU's time check admits 1e-9 |t| = 2 ms, so a point half a period
    off, a skipped and a repeated sample reach the sample-instant check, which rejects them
    with its message, after 10^4 accumulated steps as right after the start."""
    ts, t0 = 1e-3, 2e6
    for version, path in filter_fmus.items():
        s = Instance(path, version, "CS")
        try:
            s.initialize(t0, Ts=ts)
            step = raw_do_step(s)
            points = accumulated_points(t0, ts, 10_000)
            for t in points[:-1]:
                assert step(t, ts) == 0, s.messages[-1:]
            t = points[-1]
            for wrong in (t + 0.5 * ts, t + ts, t - ts, t + 0.3 * ts):
                assert step(wrong, ts) != 0
                assert "is not the next sample instant" in s.messages[-1], s.messages[-1]
            assert step(t, ts) == 0 and s.get("n_samples") == 10_001
        finally:
            s.close()


def test_cs_fmpy_simulate_late_in_time(filter_fmus: dict[str, str]) -> None:
    """FMPy forms h = t0 + (j + 1) dt - t_j: at t = 10^4 s that h is off Ts by 2e-9 Ts, which
    the former relative tolerance 1e-9 of the multiple check rejected."""
    a, t0 = 0.9, 1e4
    for path in filter_fmus.values():
        res = simulate_fmu(path, fmi_type="CoSimulation", start_time=t0, stop_time=t0 + 0.2,
                           step_size=1e-3, output_interval=1e-3, start_values={"a": a},
                           input=np.array([(0.0, 1.0)], dtype=[("time", float), ("u", float)]))
        assert len(res) == 201
        k = np.arange(len(res) - 1)
        np.testing.assert_allclose(res["y"][1:], closed_form(k, a), rtol=1e-13)


def test_me_event_updates_at_accumulated_times(filter_fmus: dict[str, str]) -> None:
    """A fixed-step Model Exchange importer that makes an event iteration at every t += Ts
    (not at the announced nextEventTime exactly) gets each sample at its own step, and the
    announced instants stay on the FMU's grid."""
    n, ts = 100_000, 1e-3
    points = accumulated_points(0.0, ts, n)
    for version, path in filter_fmus.items():
        s = Instance(path, version, "ME")
        try:
            s.initialize(0.0, Ts=ts)      # the initial event update runs sample 0
            event = raw_time_event(s)
            for k, t in enumerate(points[1:], start=1):
                status, t_next = event(t)
                assert status == 0, s.messages[-1:]
                if k % 1000 == 0:
                    assert s.get("n_samples") == k + 1, (version, k, t)
                    assert t_next == (k + 1) * ts, (version, k)
        finally:
            s.close()


def test_fmu_state_holds_the_model_memory(filter_slave: Instance) -> None:
    s = filter_slave
    s.initialize(0.0, a=0.5)
    s.set(u=1.0)
    for j in range(3):
        s.step(j * 1e-3, 1e-3)
    state = s.fmu.getFMUState()
    s.set(u=-2.0)
    s.step(3e-3, 2e-3)
    after = (s.get("y"), s.get("n_samples"))
    s.fmu.setFMUState(state)
    assert s.get("n_samples") == 3 and s.get("y") == pytest.approx(0.875, rel=1e-15)
    s.set(u=-2.0)
    s.step(3e-3, 2e-3)
    assert (s.get("y"), s.get("n_samples")) == after
    # serialized round trip
    blob = s.fmu.serializeFMUState(state)
    restored = s.fmu.deserializeFMUState(blob)
    s.fmu.setFMUState(restored)
    assert s.get("n_samples") == 3 and s.get("y") == pytest.approx(0.875, rel=1e-15)
    s.fmu.freeFMUState(restored)
    s.fmu.freeFMUState(state)


def test_reset_zeroes_the_memory(filter_slave: Instance) -> None:
    s = filter_slave
    s.initialize(0.0, a=0.5)
    s.set(u=1.0)
    s.step(0.0, 3e-3)
    assert s.get("n_samples") == 3
    s.reset()
    s.initialize(0.0, a=0.5)
    assert s.get("n_samples") == 0 and s.get("y") == 0.0


def test_manifest_rules_of_sampled_models(tmp_path: Path) -> None:
    base = tmp_path / "M"
    base.mkdir()
    (base / "filter_memory.h").write_text(FILTER_HEADER)
    (base / "model.c").write_text(FILTER_C)

    def load(text: str) -> None:
        (base / "manifest.toml").write_text(text)
        load_manifest(base / "manifest.toml")

    load(FILTER_MANIFEST)
    cases = {
        'sample_period = "a"': "unit 's'",
        'sample_period = "nope"': "no such variable",
        'memory = { header = "missing.h", type = "FilterMemory" }': "does not exist",
        'memory = { header = "filter_memory.h", type = "Filter;Memory" }': "C type",
    }
    for line, expected in cases.items():
        key = line.split(" =")[0]
        text = "\n".join(ln if not ln.startswith(key + " =") else line
                         for ln in FILTER_MANIFEST.splitlines())
        with pytest.raises(ManifestError) as info:
            load(text)
        assert expected in str(info.value), line
    # Ts without a positive min
    with pytest.raises(ManifestError, match="positive 'min'"):
        load(FILTER_MANIFEST.replace("min = 1e-6\n", ""))
    # source lists: entries relative to the list, comments skipped, bad entries named
    (base / "lib").mkdir()
    (base / "lib" / "extra.c").write_text("int extra_fn(void);\nint extra_fn(void) { return 1; }\n")
    (base / "lib" / "sources.txt").write_text("# the library\n\nextra.c\n")
    m_text = FILTER_MANIFEST.replace('sources = ["model.c"]',
                                     'sources = ["model.c"]\nsource_lists = ["lib/sources.txt"]')
    (base / "manifest.toml").write_text(m_text)
    m = load_manifest(base / "manifest.toml")
    assert [p.name for p in m.sources] == ["model.c", "extra.c"]
    (base / "lib" / "sources.txt").write_text("extra.c\nmissing.c\n")
    with pytest.raises(ManifestError, match="line 2: 'missing.c' does not exist"):
        load_manifest(base / "manifest.toml")


# ---------------------------------------------------------------------------------------
# part 2: the controller FMUs of firmware/controllers

REPO = Path(__file__).resolve().parent.parent
CONTROLLERS = sorted(p.parent.name for p in (REPO / "firmware/controllers").glob("*/manifest.toml"))


@pytest.mark.parametrize("name", CONTROLLERS)
def test_controller_fmus_validate(name: str) -> None:
    for v in ("2", "3"):
        assert validate_fmu(fmu_file(name, v)) == [], (name, v)


def test_controller_fmus_compile_exactly_the_firmware_source_list() -> None:
    """The FMU's compiled C files are the adapter, the runtime, the glue and exactly the files
    of firmware/control/sources.txt (parsed here independently of codegen)."""
    listed = [ln.strip() for ln in (REPO / "firmware/control/sources.txt").read_text().splitlines()
              if ln.strip() and not ln.strip().startswith("#")]
    runtime = {"fmi2.c", "runtime.c", "integrator.c", "model_vars.c", "exo_adapter.c",
               "vsamc_adapter.c"}
    for name in CONTROLLERS:
        with zipfile.ZipFile(fmu_file(name, "2")) as zf:
            root = ET.fromstring(zf.read("modelDescription.xml"))
        compiled = [f.get("name") for f in root.iter("File")
                    if f.get("name", "").endswith(".c")]
        compiled = compiled[:len(compiled) // 2]   # listed under ModelExchange and CoSimulation
        assert sorted(set(compiled) - runtime) == sorted(listed), name
        assert len(compiled) == len(set(compiled))


def _closed_loop(name: str, version: str, gainset: int, n: int = 1500) -> np.ndarray:
    plant = Instance("ExoskeletonPlant", version, "CS")
    ctl = Instance(name, version, "CS")
    try:
        plant.initialize(0.0, input_mode=2, theta_p=0.3, init_mode=1)
        ctl.initialize(0.0, gainset_id=gainset)
        t, ts, rows = 0.0, 1e-3, []
        for k in range(n):
            ctl.set(arm_encoder_raw=plant.get("arm_encoder_raw"),
                    motor_encoder_raw=plant.get("motor_encoder_raw"),
                    loadcell_raw=plant.get("loadcell_raw"),
                    theta_ref_ext=0.3 if k < 300 else 0.4)
            ctl.step(t, ts)
            plant.set(duty=ctl.get("duty"), dir=ctl.get("dir"), enable=ctl.get("enable"))
            plant.step(t, ts)
            t += ts
            rows.append((t, plant.get("theta_p"), ctl.get("faults"), ctl.get("i_cmd")))
        return np.array(rows)
    finally:
        ctl.close()
        plant.close()


@pytest.mark.parametrize("gainset", [1, 2])
def test_closed_loop_with_the_plant_tracks_a_reference_step(gainset: int) -> None:
    """Smoke level: PositionControl + ExoskeletonPlant (PWM path, raw sensors), 1 ms Python
    loop, reference step 0.3 -> 0.4 rad at 0.3 s: no fault, settles within 0.02 rad."""
    rows = _closed_loop("PositionControl", "2", gainset)
    assert np.all(rows[:, 2] == 0)
    late = rows[rows[:, 0] > 1.2, 1]
    assert np.all(np.abs(late - 0.4) < 0.02)
    assert np.max(rows[:, 1]) < 0.5   # no runaway


@pytest.mark.parametrize("version", ["2", "3"])
def test_controller_rejects_bad_steps_nan_and_out_of_range(version: str) -> None:
    s = Instance("GsLqrConstant", version, "CS")
    try:
        with pytest.raises(FMICallException):
            s.set(M_a=-0.1)                     # below its declared minimum
        with pytest.raises(FMICallException):
            s.set(gainset_id=7)                 # no such gain set
        s.initialize(0.0, Ts=2e-3)
        with pytest.raises(FMICallException):
            s.set(arm_encoder_raw=float("nan"))
        with pytest.raises(FMICallException):
            s.step(0.0, 1e-3)                   # half a sample period
        s.step(0.0, 4e-3)
        assert s.get("time") == pytest.approx(4e-3)
    finally:
        s.close()


@pytest.mark.parametrize("version", ["2", "3"])
def test_controller_accepts_a_million_accumulated_steps(version: str) -> None:
    """10^6 DoStep(t, Ts) with t += Ts in double (t reaches 1000 s at Ts = 1 ms, 1.7e-8 s off
    the grid; the former tolerance failed at step 11,636), then a point half a period off and
    a skipped sample are still rejected."""
    n = 1_000_000
    s = Instance("GsLqrConstant", version, "CS")
    try:
        s.initialize(0.0)
        ts = s.get("Ts")
        step = raw_do_step(s)
        t, k = 0.0, 0
        while k < n:
            if step(t, ts):
                break
            t += ts
            k += 1
        assert k == n, s.messages[-1:]
        assert abs(t - n * ts) > 1e-9   # the importer's clock did drift off the grid
        assert s.get("time") == t
        for wrong in (t + 0.5 * ts, t + ts):
            assert step(wrong, ts) != 0
        assert step(t, ts) == 0
    finally:
        s.close()


def test_controller_rejects_invalid_parameter_combination() -> None:
    """exo_params_validate through model_validate: Euler-free Tustin needs
    M_a + Ts B_a / 2 + Ts^2 G_a / 4 > 0; all zero is rejected with the library's message."""
    s = Instance("GsLqrConstant", "3", "CS")
    try:
        s.set(M_a=0.0, B_a=0.0, G_a=0.0)
        with pytest.raises(FMICallException):
            s.initialize(0.0)
        assert any("admittance" in msg for msg in s.messages)
    finally:
        s.close()


def test_admittance_reference_follows_the_discrete_filter() -> None:
    """Engineering units, constant admittance, arm at rest at theta_p = 0 with a constant
    interaction torque: theta_ref follows the Tustin discretisation of Eq. 5.1,
    1 / (M_a s^2 + B_a s + G_a), re-derived here with scipy."""
    from scipy import signal

    m_a, b_a, g_a, ts, tau = 0.06, 3.0, 1.0, 1e-3, 0.5
    s = Instance("GsLqrConstant", "2", "CS")
    try:
        s.initialize(0.0, input_units=1, M_a=m_a, B_a=b_a, G_a=g_a)
        got = []
        for k in range(400):
            s.set(theta_p_in=0.0, theta_m_in=0.0, tau_act_in=tau)
            s.step(k * ts, ts)
            got.append((s.get("theta_ref"), s.get("tau_adm")))
    finally:
        s.close()
    got_a = np.array(got)
    num, den = signal.bilinear([1.0], [m_a, b_a, g_a], fs=1.0 / ts)
    u = got_a[:, 1]
    ref = signal.lfilter(num, den, u)
    np.testing.assert_allclose(got_a[:, 0], ref, atol=2e-5 * max(1.0, np.max(np.abs(ref))))
    assert np.allclose(u, tau)           # constant admittance: tau_adm = tau_act
    assert got_a[-1, 0] > 0.05           # it moved (time constant B_a/G_a = 3 s)


def test_controller_runs_in_libcosim() -> None:
    libcosim = pytest.importorskip("libcosimpy.CosimExecution")
    from libcosimpy.CosimObserver import CosimObserver
    from libcosimpy.CosimSlave import CosimLocalSlave

    path = fmu_file("GsLqrConstant", "2")
    md = read_model_description(path)
    vr = {v.name: v.valueReference for v in md.modelVariables}
    ex = libcosim.CosimExecution.from_step_size(step_size=int(2e-3 * 1e9))  # 2 Ts
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="c"))
    ex.integer_initial_value(idx, vr["input_units"], 1)
    ex.real_initial_value(idx, vr["tau_act_in"], 0.5)
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    for _ in range(50):
        assert ex.step(1)
    theta_ref, = obs.last_real_values(idx, [vr["theta_ref"]])
    res = simulate_fmu(path, fmi_type="CoSimulation", stop_time=0.1, step_size=2e-3,
                       output_interval=2e-3, start_values={"input_units": 1, "tau_act_in": 0.5})
    assert theta_ref == pytest.approx(float(res["theta_ref"][50]), rel=1e-6)
    assert theta_ref > 0.0


def test_manifest_starts_equal_the_library_presets() -> None:
    """Each exoskeleton controller FMU's admittance starts (manifest) are the values its
    library preset sets (exo_params_set_preset, firmware/control/exo_controller.c), read
    from the C: the two places cannot drift apart."""
    import tomllib

    from orchestrator.common.control_lib import struct_defaults

    fields = ("M_a", "B_a", "G_a", "advantage", "tau_pay_hand")
    checked = 0
    for manifest in sorted((REPO / "firmware" / "controllers").glob("*/manifest.toml")):
        doc = tomllib.loads(manifest.read_text())
        if "../exo_adapter.c" not in doc["model"].get("sources", []):
            continue  # the VSA-MC controllers have no presets
        starts = {v["name"]: v["start"] for v in doc["variables"] if "start" in v}
        preset = int(starts["configuration"])
        c = struct_defaults("exo_controller.h", "exo_params", "exo_params_set_preset",
                            {f: f"p.{f}" for f in fields}, args=str(preset))
        for f in fields:
            if f in starts:
                assert float(starts[f]) == pytest.approx(c[f], rel=1e-6), (manifest.parent.name, f)
                checked += 1
    assert checked >= 8 * 4


@pytest.mark.parametrize("theta_d, limit, faulted", [
    (0.85, 0.8, True), (0.85, 0.9, False), (0.75, 0.8, False)])
def test_deflection_monitor_limit_is_a_parameter(theta_d: float, limit: float,
                                                 faulted: bool) -> None:
    """theta_d_max (SAFETY_FAULT_DEFLECTION = 0x8) is an FMU parameter: a held VSM deflection
    theta_m/n - theta_p (Eq. 4.15) beyond it latches the fault, inside it does not."""
    fmu = fmu_file("PositionControl", "2")
    theta_p = 0.5
    res = simulate_fmu(fmu, stop_time=0.05, output_interval=1e-3,
                       start_values={"input_units": 1, "theta_d_max": limit,
                                     "theta_p_in": theta_p,
                                     "theta_m_in": 270.0 * (theta_p + theta_d),
                                     "theta_ref_ext": theta_p, "reference": 1},
                       output=["faults"])
    assert bool(int(res["faults"][-1]) & 0x8) is faulted
