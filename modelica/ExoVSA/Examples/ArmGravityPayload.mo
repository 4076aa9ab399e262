within ExoVSA.Examples;
model ArmGravityPayload "Human arm (2-DoF model, arm_model 1) under gravity with a 1 kg payload in the hand, released at 0.5 rad, cuff detached (k_cuff = b_cuff = 0)"
  ExoVSA.Human.HumanArm arm(arm_model = 1, m_hand_load = 1.0, k_cuff = 0.0, b_cuff = 0.0, theta_2(start = 0.5), theta_1 = 0.0, omega_1 = 0.0, alpha_1 = 0.0, tau_h = 0.0) "Arm";
  ExoVSA.Mechanics.Fixed cuffEnd "Free end of the detached cuff";
equation
  connect(arm.flange, cuffEnd.flange);
  annotation(experiment(StartTime = 0.0, StopTime = 3.0, Tolerance = 1e-8, Interval = 0.005));
end ArmGravityPayload;
