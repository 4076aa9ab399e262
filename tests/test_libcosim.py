"""A second FMI tool: the FMI 2.0 Co-Simulation FMUs run in libcosim (libcosimpy) and
agree with FMPy's run of the same FMU."""

from __future__ import annotations

import numpy as np
import pytest
from fmpy import read_model_description, simulate_fmu

from orchestrator.common.paths import MODELS_DIR, fmu_path
from tests.cases import EXCITE

libcosimpy = pytest.importorskip("libcosimpy", reason="libcosimpy is a test dependency")

from libcosimpy.CosimExecution import CosimExecution
from libcosimpy.CosimObserver import CosimObserver
from libcosimpy.CosimSlave import CosimLocalSlave

MODELS = sorted(p.parent.name for p in MODELS_DIR.glob("*/manifest.toml"))
STEP = 1e-2
N_STEPS = 100


def libcosim_run(path: str, names: list[str], start: dict[str, float | int]) -> np.ndarray:
    md = read_model_description(path)
    vrs = {v.name: v.valueReference for v in md.modelVariables}
    types = {v.name: v.type for v in md.modelVariables}
    ex = CosimExecution.from_step_size(step_size=int(STEP * 1e9))
    idx = ex.add_local_slave(CosimLocalSlave(fmu_path=path, instance_name="m"))
    for name, value in start.items():
        if types[name] == "Real":
            ex.real_initial_value(idx, vrs[name], float(value))
        else:
            ex.integer_initial_value(idx, vrs[name], int(value))
    obs = CosimObserver.create_last_value()
    ex.add_observer(obs)
    rows = []
    for _ in range(N_STEPS):
        assert ex.step(1)
        rows.append(obs.last_real_values(idx, [vrs[n] for n in names]))
    return np.array(rows)


@pytest.mark.parametrize("model", MODELS)
def test_libcosim_agrees_with_fmpy(model: str) -> None:
    path = str(fmu_path(model, "2"))
    md = read_model_description(path)
    names = [v.name for v in md.modelVariables if v.causality == "output" and v.type == "Real"]
    start = EXCITE[model]
    ours = libcosim_run(path, names, start)
    ref = simulate_fmu(path, fmi_type="CoSimulation", stop_time=STEP * N_STEPS,
                       step_size=STEP, output_interval=STEP, start_values=start)
    for j, name in enumerate(names):
        expected = ref[name][1:N_STEPS + 1]
        scale = max(1.0, float(np.max(np.abs(expected))))
        np.testing.assert_allclose(ours[:, j], expected, rtol=0, atol=1e-6 * scale,
                                   err_msg=name)
