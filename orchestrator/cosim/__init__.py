"""Co-simulation: the system description (:mod:`.system`), its analytic input signals
(:mod:`.signals`) and the native C master that runs it (:mod:`.master`, C sources in
``native/``).  Imports only :mod:`orchestrator.common`."""
