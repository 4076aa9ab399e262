"""firmware/control/fastmath.c (minimax sine/cosine on a reduced range) against float64 libm."""

from __future__ import annotations

import ctypes as C
import math

import numpy as np
import pytest

from tests import control_lib as cl

lib = cl.load()
for _name in ("ctl_sinf", "ctl_cosf"):
    getattr(lib, _name).restype = C.c_float
    getattr(lib, _name).argtypes = [C.c_float]
lib.ctl_sincosf.restype = None
lib.ctl_sincosf.argtypes = [C.c_float, C.POINTER(C.c_float), C.POINTER(C.c_float)]

BOUND = 1.2e-7  # the accuracy fastmath.h states for |x| <= CTL_FAST_TRIG_MAX
TRIG_MAX = 6000.0


def _grid() -> np.ndarray:
    dense = np.linspace(-7.0, 7.0, 400_001)               # the angles the controllers see
    quad = np.concatenate([k * np.pi / 4 + np.array([-1e-6, 0.0, 1e-6]) for k in range(-40, 41)])
    wide = np.random.default_rng(5).uniform(-TRIG_MAX, TRIG_MAX, 200_000)
    tiny = np.array([0.0, -0.0, 1e-30, -1e-30, 1e-8, 3e-4])
    return np.concatenate([dense, quad, wide, tiny]).astype(np.float32)


@pytest.fixture(scope="module")
def batch(tmp_path_factory):
    """fastmath.c with a loop over arrays, compiled with the library's flags (one ctypes call
    per array instead of one per value)."""
    import subprocess

    d = tmp_path_factory.mktemp("fastmath")
    shim = d / "batch.c"
    shim.write_text(
        '#include "fastmath.h"\n'
        "void batch(const float *x, float *s, float *c, float *s2, float *c2, int n) {\n"
        "    for (int i = 0; i < n; ++i) {\n"
        "        s[i] = ctl_sinf(x[i]); c[i] = ctl_cosf(x[i]); ctl_sincosf(x[i], &s2[i], &c2[i]);\n"
        "    }\n}\n")
    so = d / "libbatch.so"
    subprocess.run([cl.compiler(), *cl.CFLAGS, "-fPIC", "-shared", f"-I{cl.CONTROL}",
                    str(cl.CONTROL / "fastmath.c"), str(shim), "-o", str(so), "-lm"], check=True)
    blib = C.CDLL(str(so))

    def run(x: np.ndarray):
        x = np.ascontiguousarray(x, dtype=np.float32)
        outs = [np.empty_like(x) for _ in range(4)]
        ptr = C.POINTER(C.c_float)
        blib.batch(x.ctypes.data_as(ptr), *(o.ctypes.data_as(ptr) for o in outs), C.c_int(len(x)))
        return outs

    return run


def test_sine_and_cosine_within_the_stated_bound_of_libm(batch) -> None:
    xs = _grid()
    s, c, s2, c2 = batch(xs)
    assert np.array_equal(s, s2) and np.array_equal(c, c2)  # shared reduction, same result
    # a spot check that the batch build is the library's function
    assert s[100] == lib.ctl_sinf(float(xs[100])) and c[7] == lib.ctl_cosf(float(xs[7]))
    xd = xs.astype(np.float64)  # the float inputs, exactly
    s_err = float(np.max(np.abs(s - np.sin(xd))))
    c_err = float(np.max(np.abs(c - np.cos(xd))))
    assert s_err <= BOUND and c_err <= BOUND, (s_err, c_err)
    # and the bound is not loose by orders of magnitude: float rounding alone is ~6e-8
    assert max(s_err, c_err) > 3e-8


def test_odd_even_symmetry_and_exact_values(batch) -> None:
    assert lib.ctl_sinf(0.0) == 0.0 and lib.ctl_cosf(0.0) == 1.0
    for x in np.linspace(0.01, 20.0, 97, dtype=np.float32):
        assert lib.ctl_sinf(float(-x)) == -lib.ctl_sinf(float(x))
        assert lib.ctl_cosf(float(-x)) == lib.ctl_cosf(float(x))
    x = np.linspace(0.0, 50.0, 100_001, dtype=np.float32)
    sp, cp, _, _ = batch(x)
    sn, cn, _, _ = batch(-x)
    assert np.array_equal(sn, -sp) and np.array_equal(cn, cp)


@pytest.mark.parametrize("x", [math.inf, -math.inf, math.nan, 1e6, -3.0e7, 1e30])
def test_outside_the_fast_range_goes_to_libm(x: float) -> None:
    s, c = lib.ctl_sinf(x), lib.ctl_cosf(x)
    if math.isfinite(x):
        xf = float(np.float32(x))
        assert abs(s - math.sin(xf)) <= 1.2e-7 and abs(c - math.cos(xf)) <= 1.2e-7
    else:
        assert math.isnan(s) and math.isnan(c)
