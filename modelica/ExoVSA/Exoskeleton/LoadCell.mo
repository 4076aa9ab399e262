within ExoVSA.Exoskeleton;
model LoadCell "Load cell with HX711 between the cuff and the link: measures tau_act (thesis Eq. 6.6 inverted, section 6.3)"
  parameter Real loadcell_gain(unit = "N.m") "Calibration slope, tau_act = gain raw + offset";
  parameter Real loadcell_offset(unit = "N.m") "Calibration offset";
  ExoVSA.Interfaces.Flange_a flange_a "Cuff side: the interaction torque enters here";
  ExoVSA.Interfaces.Flange_b flange_b "Link side";
  Real tau_act(unit = "N.m") "Interaction torque tau_act transmitted to the link (Eq. 3.14)";
  output Real loadcell_raw(unit = "1") "HX711 counts, integer-valued, 24-bit signed";
equation
  flange_a.phi = flange_b.phi;
  flange_a.tau + flange_b.tau = 0;
  tau_act = flange_a.tau;
  loadcell_raw = noEvent(min(max(floor((tau_act - loadcell_offset) / loadcell_gain + 0.5), -8388608.0), 8388607.0));
end LoadCell;
