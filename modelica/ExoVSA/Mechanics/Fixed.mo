within ExoVSA.Mechanics;
model Fixed "Flange fixed at an angle"
  parameter Real phi0(unit = "rad") = 0.0 "Angle of the fixed flange";
  ExoVSA.Interfaces.Flange_b flange "Fixed flange";
equation
  flange.phi = phi0;
end Fixed;
