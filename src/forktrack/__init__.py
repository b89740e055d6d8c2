"""forktrack: simulate and evaluate multi-sensor location and tracking of forklifts indoors.

The data flow (see docs/ and shared design): scenario -> vehicle kinematics -> truth ->
link tracer + sensors -> measurement streams -> locator (IEKF) -> metrics -> report.
"""

__version__ = "0.1.0"
