within ExoVSA.Examples;
model MotorInputM1_1 "Motor input u = 1 A, M = 1.1 kg (thesis section 3.2.3, Fig. 3.8): current step at t = 0 from rest with an unloaded VSM"
  ExoVSA.Exoskeleton.ExoskeletonPlant plant(M_payload = 1.1, input_mode = 1, init_mode = 1, i_cmd = 1.0, duty = 0.1, dir = true, enable = true) "Exoskeleton with payload, no user attached";
  annotation(experiment(StartTime = 0.0, StopTime = 0.6, Tolerance = 1e-8, Interval = 0.002));
end MotorInputM1_1;
