within ExoVSA.Interfaces;
connector Flange_b "Rotational flange (empty: driven side)"
  Real phi(unit = "rad") "Absolute rotation angle of the flange";
  flow Real tau(unit = "N.m") "Cut torque acting on the component through the flange";
end Flange_b;
