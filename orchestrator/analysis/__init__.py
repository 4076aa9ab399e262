"""Control analysis: the linear stability engine of the coupled loop (:mod:`.stability`), the
declarative grids over it (:mod:`.grid`, files in ``grids/``), the thesis' own closed-loop
matrices (:mod:`.thesis_matrices`), the nonlinear confirmation by sweeps (:mod:`.confirm`) and
the LQR gain design (:mod:`.gain_design`, GAIN_DESIGN.md).  Imports the packages below it
(sweeps, scenarios, cosim, common) and :mod:`codegen`."""
