"""h2plant: plant model of a car with a Kinetic H2 hydraulically interconnected suspension.

Sub-packages
------------
hydraulics  component equations, resistive-network assembly, netlist -> CasADi ODE
multibody   symbolic multibody core (frames, bodies, loop closure, projected equations)
vehicle     five-link corner, tyres, chassis, rigs (4-poster, road), reference car
plant       coupling of hydraulics and multibody into one ODE per FMU variant
plant_spec  the plant contract (PlantSpec) used by fmu, scenarios, control and reference
fmu         CasADi -> C (fmu.codegen), variable table, modelDescription.xml, packaging
scenarios   the paper's experiments driven through fmpy
control     linearisation and semi-active controller design
"""

__version__ = "0.1.0"
