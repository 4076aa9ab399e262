within ExoVSA.Examples;
model VSMCurves "Torque and stiffness curves of the three VSM variants (thesis Fig. 3.6/Eqs. 3.8-3.11, VSA-MC Fig. 9): deflection ramped from -1 rad to 1 rad"
  parameter Real theta_max(unit = "rad") = 1.0 "Largest deflection of the ramp";
  parameter Real T(unit = "s") = 1.0 "Duration of the ramp";
  ExoVSA.Mechanics.Position input_flange(phi_ref = theta_max * (2 * time / T - 1)) "Input flange moved along the ramp";
  ExoVSA.Mechanics.Fixed output_flange "Output flange held at 0";
  ExoVSA.Mechanics.Position input_flange2(phi_ref = theta_max * (2 * time / T - 1));
  ExoVSA.Mechanics.Fixed output_flange2;
  ExoVSA.Mechanics.Position input_flange3(phi_ref = theta_max * (2 * time / T - 1));
  ExoVSA.Mechanics.Fixed output_flange3;
  ExoVSA.VSM.Polynomial polynomial "vsm_type 1";
  ExoVSA.VSM.Geometric geometric "vsm_type 2";
  ExoVSA.VSM.Magnetic magnetic "vsm_type 3";
equation
  connect(input_flange.flange, polynomial.flange_a);
  connect(polynomial.flange_b, output_flange.flange);
  connect(input_flange2.flange, geometric.flange_a);
  connect(geometric.flange_b, output_flange2.flange);
  connect(input_flange3.flange, magnetic.flange_a);
  connect(magnetic.flange_b, output_flange3.flange);
  annotation(experiment(StartTime = 0.0, StopTime = 1.0, Tolerance = 1e-8, Interval = 0.01));
end VSMCurves;
