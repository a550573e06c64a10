"""``urhrc.model``: the robot description pytree, kinematics, dynamics, effects, regressors, the MuJoCo builder.

Pure functions over frozen pytrees; no files (model folders are read and written by :mod:`urhrc.io`).
"""
