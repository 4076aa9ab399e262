within ExoVSA.Mechanics;
model Position "Flange moved along a prescribed angle (ideal position source)"
  input Real phi_ref(unit = "rad") "Prescribed flange angle (must be differentiable)";
  ExoVSA.Interfaces.Flange_b flange "Driven flange";
equation
  flange.phi = phi_ref;
end Position;
