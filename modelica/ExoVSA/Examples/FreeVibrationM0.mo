within ExoVSA.Examples;
model FreeVibrationM0 "Free vibrations, M = 0 kg (thesis section 3.2.3, Fig. 3.8): link released at 0.4 rad, motor side held by the self-locking worm gear"
  ExoVSA.Exoskeleton.ExoskeletonPlant plant(M_payload = 0.0, init_mode = 0, theta_m_start = 0.0, theta_p_start = 0.4, i_cmd = 0.0, duty = 0.1, dir = true, enable = true) "Exoskeleton, no user attached";
  annotation(experiment(StartTime = 0.0, StopTime = 3.0, Tolerance = 1e-8, Interval = 0.005));
end FreeVibrationM0;
