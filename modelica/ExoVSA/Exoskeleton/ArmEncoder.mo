within ExoVSA.Exoskeleton;
model ArmEncoder "RLS RMB20 arm encoder read by the 12-bit ADC: counts from the link angle (thesis Eq. 6.3 inverted, section 6.3)"
  parameter Real arm_enc_gain(unit = "rad") "Calibration slope, theta_p = gain raw + offset";
  parameter Real arm_enc_offset(unit = "rad") "Calibration offset";
  parameter Integer adc_max "Largest ADC code";
  ExoVSA.Interfaces.Flange_a flange "Measured flange (no torque)";
  output Real arm_encoder_raw(unit = "1") "ADC counts, integer-valued";
equation
  flange.tau = 0;
  arm_encoder_raw = noEvent(min(max(floor((flange.phi - arm_enc_offset) / arm_enc_gain + 0.5), 0.0), adc_max));
end ArmEncoder;
