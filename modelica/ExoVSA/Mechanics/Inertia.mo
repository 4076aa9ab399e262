within ExoVSA.Mechanics;
model Inertia "Rigid rotating body"
  parameter Real J(unit = "kg.m2", min = 0.0) = 1.0 "Moment of inertia";
  ExoVSA.Interfaces.Flange_a flange "Flange of the body";
  Real phi(unit = "rad") "Angle of the body";
  Real w(unit = "rad/s") "Angular speed";
equation
  phi = flange.phi;
  der(phi) = w;
  J * der(w) = flange.tau;
end Inertia;
