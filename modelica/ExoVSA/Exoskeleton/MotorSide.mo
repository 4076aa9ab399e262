within ExoVSA.Exoskeleton;
model MotorSide "Motor rotor with gearbox input: J_tot, viscous B_m + beta B_vsm, Coulomb T_cg, torque k_t i (thesis Eqs. 3.12/3.13, Eq. 6.1)"
  parameter Real J_tot(unit = "kg.m2") "Total motor-side inertia J_tot (Eq. 3.13, Table 3.4)";
  parameter Real B_m(unit = "N.m.s/rad") "Motor viscous damping B_m (Eq. 3.12)";
  parameter Real B_vsm(unit = "N.m.s/rad") "VSM damping B_vsm, reflected as beta B_vsm (Eq. 3.12)";
  parameter Real beta(unit = "1") "Gear efficiency factor beta = eta/n^2 (Eq. 3.12)";
  parameter Real T_cg(unit = "N.m") "Gearbox Coulomb friction T_c,g (Eq. 3.12)";
  parameter Real omega_eps_m(unit = "rad/s") "Regularisation speed of tanh(omega_m/omega_eps_m) (assumption)";
  parameter Real k_t(unit = "N.m/A") "Torque constant k_t (Eq. 6.1)";
  input Real i_motor(unit = "A") "Motor current";
  ExoVSA.Interfaces.Flange_b flange "Motor shaft to the gear (angle theta_m)";
  Real theta_m(unit = "rad", nominal = 100) "Motor angle theta_m (nominal: the FMU manifest's, n = 270 times the link side)";
  Real omega_m(unit = "rad/s", nominal = 100) "Motor speed (nominal: the FMU manifest's)";
  Real tau_m(unit = "N.m") "Motor torque tau_m = k_t i_motor (Eq. 6.1)";
equation
  theta_m = flange.phi;
  der(theta_m) = omega_m;
  tau_m = k_t * i_motor;
  // Eq. 3.12; flange.tau = -tau_reflected from the worm gear
  J_tot * der(omega_m) = tau_m - (B_m + beta * B_vsm) * omega_m - T_cg * tanh(omega_m / omega_eps_m) + flange.tau;
end MotorSide;
