"""Orchestrator: loads the project's FMUs with FMPy, runs experiments and writes results."""

__version__ = "0.1.0"
