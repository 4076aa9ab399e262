within ExoVSA.Exoskeleton;
block EsconDriver "ESCON 50/5 in current mode: current command (input_mode 1) or PWM duty/direction/enable (input_mode 2, thesis Eq. 6.2 inverted); ideal current loop"
  parameter Integer input_mode "1 current command i_cmd, 2 PWM duty/dir/enable";
  parameter Real I_max(unit = "A") "Maximum current I_max (Eq. 6.2, Appendix C: 5 A)";
  parameter Integer pwm_resolution "PWM levels P_res (Eq. 6.2: 4096)";
  parameter Real duty_zero(unit = "1") "Duty cycle of zero current (10 %, section 6.1.2)";
  parameter Real duty_threshold(unit = "1") "Lowest registered duty cycle (1.59 %, section 6.1.2)";
  input Real i_cmd(unit = "A") "input_mode 1: current command";
  input Real duty(unit = "1") "input_mode 2: PWM duty cycle 0..1";
  input Boolean dir "input_mode 2: direction pin (true = positive current)";
  input Boolean enable "Motor enable pin (false = zero current in both modes)";
  output Real i_motor(unit = "A") "Motor current delivered (ideal current loop, assumption)";
  output Real duty_quantised(unit = "1") "input_mode 2: duty after quantisation to pwm_resolution levels, else 0";
equation
  duty_quantised = ExoVSA.Exoskeleton.Functions.quantisedDuty(input_mode, duty, pwm_resolution);
  i_motor = ExoVSA.Exoskeleton.Functions.motorCurrent(input_mode, i_cmd, duty, dir, enable, I_max, pwm_resolution, duty_zero, duty_threshold);
  annotation(Documentation(info = "<html><p>Eq. 6.2 maps current to duty as
duty = 0.1 + |i|/I_max (10 % = 0 A); inverted: |i| = (duty - duty_zero) I_max clamped to
[0, I_max], sign from <code>dir</code>; below 1.59 % the ESCON registers no PWM (0 A); between
1.59 % and 10 % the current is 0 (assumption). The duty is quantised to the 12-bit PWM. Like the
FMU the driver is sampled: it generates no events (functions, no event-generating
relations in equations).</p></html>"));
end EsconDriver;
