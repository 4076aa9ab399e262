within ExoVSA.Examples;
model MagneticCouplerSlip "Exoskeleton-sized magnetic coupler (VSA-MC Eqs. 6-11) driven through three pole pairs: deflection ramped from 0 to 7 rad, the coupler pushes through (slips) at every 100 % equivalent deflection"
  parameter Real rate(unit = "rad/s") = 7.0 "Deflection rate of the ramp";
  ExoVSA.Mechanics.Position input_flange(phi_ref = rate * time) "Input flange driven along the ramp";
  ExoVSA.Mechanics.Fixed output_flange "Output flange held at 0";
  ExoVSA.VSM.Magnetic coupler "Magnetic coupler VSM (vsm_type 3)";
equation
  connect(input_flange.flange, coupler.flange_a);
  connect(coupler.flange_b, output_flange.flange);
  annotation(experiment(StartTime = 0.0, StopTime = 1.0, Tolerance = 1e-8, Interval = 0.001));
end MagneticCouplerSlip;
