within ExoVSA;
package Mechanics "Minimal rotational mechanics: inertia, fixed flange, position and torque sources"
end Mechanics;
