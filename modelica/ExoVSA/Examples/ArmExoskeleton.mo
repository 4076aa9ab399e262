within ExoVSA.Examples;
model ArmExoskeleton "Human arm (2-DoF, 0.5 kg in the hand) attached to the exoskeleton by the cuff, constant motor current 0.3 A and constant voluntary torque 0.2 N m"
  ExoVSA.Exoskeleton.ExoskeletonPlant plant(M_payload = 0.0, input_mode = 1, init_mode = 1, i_cmd = 0.3, duty = 0.1, dir = true, enable = true) "Exoskeleton";
  ExoVSA.Human.HumanArm arm(arm_model = 1, m_hand_load = 0.5, theta_1 = 0.0, omega_1 = 0.0, alpha_1 = 0.0, tau_h = 0.2) "User's arm";
equation
  connect(arm.flange, plant.flange);
  annotation(experiment(StartTime = 0.0, StopTime = 2.0, Tolerance = 1e-8, Interval = 0.005));
end ArmExoskeleton;
