"""Parameter files and the trained default turbine-torque model shipped with dls-can."""
