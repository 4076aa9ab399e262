within ExoVSA;
package Interfaces "Rotational flange connectors and the partial VSM"
  annotation(Documentation(info = "<html><p>Minimal rotational connectors with the variables
of Modelica.Mechanics.Rotational.Interfaces.Flange_a/b (absolute angle <code>phi</code>,
cut torque <code>tau</code>, flow): the package does not depend on the Modelica Standard
Library. <code>tau</code> is the torque acting on the component through the flange.</p></html>"));
end Interfaces;
