within ExoVSA.Examples;
model MagneticJointSlip "VSA-MC joint with the motor torque above the coupler's push-through torque: the coupler slips pole pair after pole pair (VSA-MC, 'The design of the joint')"
  ExoVSA.Joint.MagneticVSAJoint joint(tau_m = 150.0, tau_sigma = 0.0, tau_ext = 0.0, theta(start = 0.05)) "Joint, stiffest gap";
  annotation(experiment(StartTime = 0.0, StopTime = 1.0, Tolerance = 1e-8, Interval = 0.001));
end MagneticJointSlip;
