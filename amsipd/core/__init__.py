"""The numeric core: models, angles, kinematics, compiled kernels, the AMSIP index, closures and
the global exploration. Importing the package loads nothing; each module imports what it uses."""
