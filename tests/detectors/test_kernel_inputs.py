"""Each built-in detector's kernel is compiled for one type of input arrays, whichever
way it is called: in-process on a trace, on a read-only record (a contestant's mapped
measurements), or one sample at a time by ``update``."""

import dataclasses

import numpy as np
import pytest
from fdi_bench.detectors.diff_residual import diff_residual_run
from fdi_bench.detectors.sm_uio import sm_uio_run
from fdi_bench.detectors.sto import sto_run

import fdi_bench
from fdi_bench.detect.linear_observer import observer_run
from fdi_bench.detect.measurements import as_measurements
from fdi_bench.numerics import kernel_input

# spec -> (kernel, how many of its first arguments are measurement arrays)
KERNELS = {
    "sm-uio": (sm_uio_run, 3),
    "diff-residual": (diff_residual_run, 2),
    "kalman": (observer_run, 2),
    "sto": (sto_run, 2),
}


def _read_only(meas):
    def frozen(a):
        a = np.array(a)
        a.flags.writeable = False
        return a

    return dataclasses.replace(meas, angles=frozen(meas.angles), inputs=frozen(meas.inputs))


@pytest.mark.parametrize("spec", KERNELS)
def test_a_kernel_has_one_signature_for_writable_read_only_and_streamed_inputs(
    spec, fault_free_trace
):
    meas = as_measurements(fault_free_trace).slice(2000)
    det = fdi_bench.get_detector(spec)
    batch = det.run(meas).values
    assert np.array_equal(det.run(_read_only(meas)).values, batch)
    det.reset(meas.info)
    streamed = [det.update(meas.t[k], meas.outputs[k], meas.inputs[k]) for k in range(5)]
    assert np.array_equal(np.asarray(streamed), batch[:5])

    kernel, n_arrays = KERNELS[spec]
    kinds = {sig[:n_arrays] for sig in kernel.signatures}
    assert len(kinds) == 1, kinds  # one compiled type per argument, not one per caller
    for t in next(iter(kinds)):
        assert (t.mutable, t.layout, str(t.dtype)) == (False, "C", "float64")


def test_kernel_input_is_a_read_only_view_where_it_can_be_and_a_copy_where_not():
    a = np.arange(12.0).reshape(4, 3)
    v = kernel_input(a)
    assert np.shares_memory(v, a) and not v.flags.writeable and a.flags.writeable
    col = kernel_input(a[:, 1:])  # not contiguous: a contiguous copy
    assert not np.shares_memory(col, a) and col.flags.c_contiguous
    assert np.array_equal(col, a[:, 1:]) and not col.flags.writeable
    ints = kernel_input(np.arange(3))
    assert ints.dtype == np.float64 and np.array_equal(ints, [0.0, 1.0, 2.0])
