within ExoVSA;
package Exoskeleton "The exoskeleton plant (thesis chapter 3, Table 3.4) with its ESCON driver (section 6.1.2) and sensors (section 6.3)"
  annotation(Documentation(info = "<html><p>The parts are the ones the ExoskeletonPlant FMU
contains, as separate components connected by flanges: <code>EsconDriver</code> (Eq. 6.2),
<code>MotorSide</code> (Eqs. 3.12/3.13), <code>WormGear</code> (self-locking blend),
the replaceable VSM, <code>Link</code> (Eq. 3.14), <code>LoadCell</code>,
<code>ArmEncoder</code>, <code>MotorEncoder</code> (Eqs. 6.3, 6.5, 6.6). The components'
parameters have no defaults: they are set by <code>ExoskeletonPlant</code>, whose parameter
declarations are generated from the FMU manifest.</p></html>"));
end Exoskeleton;
