within ExoVSA.Examples;
model MagneticJointSlip "VSA-MC joint whose link is held back by an external torque while the motor drives forward, both above the coupler's push-through torque: the coupler slips pole pair after pole pair (VSA-MC, 'The design of the joint')"
  ExoVSA.Joint.MagneticVSAJoint joint(tau_m = 150.0, tau_sigma = 0.0, tau_ext = -150.0, theta(start = 0.05)) "Joint, stiffest gap";
  annotation(experiment(StartTime = 0.0, StopTime = 0.3, Tolerance = 1e-8, Interval = 0.001));
end MagneticJointSlip;
