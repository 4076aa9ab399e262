within ExoVSA;
package Examples "Experiments: VSM curves, thesis section 3.2.3 (free vibrations, motor input), arm under gravity, magnetic slip, coupled arm and exoskeleton"
  annotation(Documentation(info = "<html><p>Each example is simulated by the test suite in
an independent Modelica engine and compared with the corresponding FMU(s) run in FMPy with
the same parameters and inputs (tests/test_modelica_equivalence.py). The release angle
(0.4 rad) and durations of the section 3.2.3 experiments are assumptions (Fig. 3.8 only
shows them), the same as orchestrator/interop/verification.py.</p></html>"));
end Examples;
