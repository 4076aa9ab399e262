within ExoVSA.Exoskeleton;
model WormGear "Massless gear train n_gear with the thesis' efficiency factor and worm-gear self-locking (Eq. 3.12 term n beta tau_vsm)"
  parameter Real n_gear(unit = "1") "Total gear ratio n (Eq. 3.12)";
  parameter Real beta(unit = "1") "Gear efficiency factor beta of Eq. 3.12 (1/(eta n^2) by default)";
  parameter Real eta_back(unit = "1") "Back-driving factor (assumption; 0 = self-locking)";
  parameter Real omega_eps_lock(unit = "rad/s") "Regularisation speed of the power-flow blend (assumption)";
  parameter Real tau_eps_lock(unit = "N.m") "Regularisation torque of the power-flow blend (assumption)";
  ExoVSA.Interfaces.Flange_a flange_a "Motor side, angle theta_m";
  ExoVSA.Interfaces.Flange_b flange_b "Output to the VSM input flange, angle theta_m/n";
  Real omega_m(unit = "rad/s") "Motor speed";
  Real tau_vsm(unit = "N.m") "Torque the gear output delivers to the VSM (= tau_vsm)";
  Real w_drive(unit = "1") "Power-flow weight: 1 motor drives the link, 0 link would back-drive the motor";
  Real tau_reflected(unit = "N.m") "VSM torque reflected on the motor";
equation
  flange_a.phi = n_gear * flange_b.phi;
  omega_m = der(flange_a.phi);
  tau_vsm = -flange_b.tau;
  w_drive = 0.5 * (1 + tanh(omega_m / omega_eps_lock) * tanh(tau_vsm / tau_eps_lock));
  tau_reflected = (w_drive + (1 - w_drive) * eta_back) * n_gear * beta * tau_vsm;
  flange_a.tau = tau_reflected;
  annotation(Documentation(info = "<html><p>Eq. 3.12 reflects n beta tau_vsm onto the
motor; that holds while the motor drives the load. When the link would back-drive the
motor the worm gear passes only eta_back of it (0 = self-locking, sections 3.2.3/6.1):
tau_reflected = (w + (1 - w) eta_back) n beta tau_vsm with the smooth power-flow weight
w = 0.5 (1 + tanh(omega_m/omega_eps_lock) tanh(tau_vsm/tau_eps_lock)) (assumption). With the
default beta = 1/(eta n^2) the driven gear divides the load torque by its efficiency
(n beta = 1/(eta n)), the convention under which Eq. 3.13 reproduces Table 3.4's J_tot
(fmus/models/README.md, Efficiency).</p></html>"));
end WormGear;
