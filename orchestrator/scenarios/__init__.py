"""The seeds' experiments: scenario files (``library/*.toml``, format in :mod:`.definition`),
their signal metrics (:mod:`.metrics`), verdicts against the seed (:mod:`.evaluation`), runs
(:mod:`.run`), figures (:mod:`.plots`) and the HTML report (:mod:`.report`).  Imports
:mod:`orchestrator.cosim` and :mod:`orchestrator.common`."""
