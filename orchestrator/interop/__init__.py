"""Other FMI tools: SSP 1.0 export (:mod:`.ssp`), single-FMU runs through FMPy
(:mod:`.fmpy_run`) and the model-verification experiments of thesis section 3.2.3 run with
it (:mod:`.verification`).  Imports scenarios, cosim and common."""
