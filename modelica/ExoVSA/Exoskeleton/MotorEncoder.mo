within ExoVSA.Exoskeleton;
model MotorEncoder "Motor encoder counter: counts from the motor angle (thesis Eq. 6.5 / Appendix C inverted, section 6.3)"
  parameter Real motor_enc_gain(unit = "rad") "Calibration slope, theta_m = gain raw + offset";
  parameter Real motor_enc_offset(unit = "rad") "Calibration offset";
  ExoVSA.Interfaces.Flange_a flange "Measured flange (no torque)";
  output Real motor_encoder_raw(unit = "1") "Counter value, integer-valued (floor: counter semantics)";
equation
  flange.tau = 0;
  motor_encoder_raw = noEvent(min(max(floor((flange.phi - motor_enc_offset) / motor_enc_gain), -2147483648.0), 2147483647.0));
end MotorEncoder;
