package ExoVSA "Assistive arm exoskeleton with a variable stiffness mechanism (VSM), human arm and the VSA-MC magnetic joint: the physics of the project's model FMUs"
  annotation(
    version = "0.1.0",
    Documentation(info = "<html>
<p>Modelica models of the assistive arm exoskeleton with a variable stiffness mechanism
of the thesis (seed 000, chapters 3 and 6) and of the VSA-MC joint with a magnetic coupler
(seed 001). They carry the same equations, parameter names, defaults and units as the
project's model FMUs (<code>fmus/models/</code>); the parameter declarations are generated
from the FMU manifests (<code>modelica/exovsa_tools.py</code>) and the test suite simulates
every example here and the corresponding FMUs and compares the trajectories
(<code>tests/test_modelica_equivalence.py</code>).</p>
<p>Standard Modelica 3.x only; the package does not use the Modelica Standard Library so that
it loads in every tool (and in the pure-Python engine the tests use); its rotational flange
connectors <code>Interfaces.Flange_a/Flange_b</code> have the same two variables as
<code>Modelica.Mechanics.Rotational.Interfaces.Flange_a/b</code> (<code>phi</code>,
<code>flow tau</code>).</p>
<p>Conventions: SI units; VSM deflection <code>theta_d = theta_m/n - theta_p</code> (thesis
Eq. 4.15), i.e. input flange minus output flange; positive <code>tau_vsm</code> drives the
link in positive <code>theta_p</code>; angle 0 = link hanging down.</p>
<p>Sub-packages: <code>Interfaces</code> (flanges, partial VSM), <code>Mechanics</code>
(inertia, sources, fixed), <code>VSM</code> (polynomial, geometric, magnetic variants),
<code>Exoskeleton</code> (driver, worm gear, motor side, link, sensors, plant),
<code>Human</code> (arm with cuff), <code>Joint</code> (VSA-MC joint), <code>Examples</code>.</p>
</html>"));
end ExoVSA;
