within ExoVSA;
package VSM "VSM variants: polynomial fit, geometric rubber-band model, magnetic coupler"
  annotation(Documentation(info = "<html><p>Each variant extends
<code>Interfaces.PartialVSM</code>, so a model that declares
<code>replaceable model VSMModel = ExoVSA.VSM.Polynomial constrainedby ExoVSA.Interfaces.PartialVSM</code>
can be given another spring by <code>redeclare model VSMModel = ExoVSA.VSM.Geometric</code>.
The FMUs select the same variants with <code>vsm_type</code> 1, 2, 3 (fmus/physics/vsm.c).</p></html>"));
end VSM;
