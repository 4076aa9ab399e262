"""The `exo` toolchain above the FMU builder (:mod:`codegen`), one subpackage per job, each
importing only the ones below it (tests/test_layout.py checks the order):

    cli         the `exo` command
    hardware    DUE firmware build, processor-in-the-loop, telemetry
    interop     SSP export, FMPy runs, the section 3.2.3 verification experiments
    analysis    stability engine and grids, thesis matrices, confirmation, LQR gain design
    sweeps      batch parameter sweeps (local processes or Dask)
    scenarios   the seeds' experiments: definition, metrics, verdicts, runs, plots, report
    cosim       system description, input signals, the native C master
    common      paths, result files, host builds of the firmware C
"""

__version__ = "0.1.0"
