"""The DUE board: the ARM firmware build (:mod:`.firmware`), processor-in-the-loop emulation
(:mod:`.pil`) and the serial telemetry link (:mod:`.telemetry`).  Imports scenarios, cosim and
common."""
