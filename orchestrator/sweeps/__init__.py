"""Batch parameter sweeps of systems and scenarios, locally or on Dask (:mod:`.sweep`).
Imports :mod:`orchestrator.scenarios`, :mod:`orchestrator.cosim`, :mod:`orchestrator.common`."""
