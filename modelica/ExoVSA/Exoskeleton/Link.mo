within ExoVSA.Exoskeleton;
model Link "Exoskeleton forearm with payload: J_link, viscous B_vsm + B_p, Coulomb T_cp, gravity (thesis Eq. 3.14, Table 3.4)"
  parameter Real J_link(unit = "kg.m2") "Link inertia (J_p, plus M l_M^2 if the payload adds inertia)";
  parameter Real B_vsm(unit = "N.m.s/rad") "VSM damping on the link side (Eq. 3.14)";
  parameter Real B_p(unit = "N.m.s/rad") "Link viscous damping B_p (Eq. 3.14)";
  parameter Real T_cp(unit = "N.m") "Link Coulomb friction T_c,p (Eq. 3.14)";
  parameter Real omega_eps_p(unit = "rad/s") "Regularisation speed of tanh(omega_p/omega_eps_p) (assumption)";
  parameter Real m_p(unit = "kg") "Link mass m_p (Table 3.4)";
  parameter Real l_p(unit = "m") "Link centre-of-mass distance l_p (Table 3.4)";
  parameter Real M_payload(unit = "kg") "Payload mass M";
  parameter Real l_M(unit = "m") "Payload distance l_M (Table 3.4)";
  parameter Real g(unit = "m/s2") "Gravity g (Table 3.4)";
  ExoVSA.Interfaces.Flange_a flange "Link flange (VSM output, cuff/load cell)";
  Real theta_p(unit = "rad") "Link angle theta_p, 0 = hanging down";
  Real omega_p(unit = "rad/s") "Link speed";
  Real tau_pay(unit = "N.m") "Payload gravity torque (M l_M + m_p l_p) g sin(theta_p) (Eq. 3.14)";
equation
  theta_p = flange.phi;
  der(theta_p) = omega_p;
  tau_pay = (M_payload * l_M + m_p * l_p) * g * sin(theta_p);
  // Eq. 3.14; flange.tau = tau_vsm + tau_act
  J_link * der(omega_p) = flange.tau - (B_vsm + B_p) * omega_p - T_cp * tanh(omega_p / omega_eps_p) - tau_pay;
end Link;
