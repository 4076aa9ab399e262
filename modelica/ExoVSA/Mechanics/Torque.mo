within ExoVSA.Mechanics;
model Torque "External torque acting on a flange"
  input Real tau(unit = "N.m") "Torque driving the flange in its positive direction";
  ExoVSA.Interfaces.Flange_b flange "Flange the torque acts on";
equation
  flange.tau = -tau;
end Torque;
