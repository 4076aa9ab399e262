within ExoVSA.Interfaces;
partial model PartialVSM "Variable stiffness mechanism between an input flange (motor side, theta_m/n) and an output flange (link, theta_p)"
  ExoVSA.Interfaces.Flange_a flange_a "Input flange, angle theta_m/n (thesis Eq. 4.15)";
  ExoVSA.Interfaces.Flange_b flange_b "Output flange, the link angle theta_p (thesis Eq. 3.14)";
  Real theta_d(unit = "rad") "Deflection theta_d = theta_in - theta_out = theta_m/n - theta_p (thesis Eq. 4.15)";
  Real tau_elastic(unit = "N.m") "Elastic VSM torque tau(theta_d) of the variant (thesis Eqs. 3.8/3.10, VSA-MC Eq. 6)";
  Real tau_vsm(unit = "N.m") "VSM torque on the output flange (positive drives theta_p positive)";
  Real k_vsm(unit = "N.m/rad") "VSM stiffness K_vsm = d tau_elastic/d theta_d (thesis Eqs. 3.9/3.11, VSA-MC Eq. 11)";
equation
  theta_d = flange_a.phi - flange_b.phi;
  tau_vsm = tau_elastic;
  // the VSM pushes the output flange forward and the input flange back by tau_vsm
  flange_b.tau = -tau_vsm;
  flange_a.tau = tau_vsm;
  annotation(Documentation(info = "<html><p>Extend it and give <code>tau_elastic</code> and
<code>k_vsm</code> as functions of <code>theta_d</code>. The VSM FMU's relative damping
<code>d_vsm</code> (assumption, default 0) is <code>ExoVSA.VSM.Damper</code> connected in
parallel; the plant's damping is B_vsm (absolute, thesis Eqs. 3.12/3.14). Each variant declares <code>final parameter Integer vsm_type</code>, the value
of the FMUs' parameter of the same name that selects it.</p></html>"));
end PartialVSM;
