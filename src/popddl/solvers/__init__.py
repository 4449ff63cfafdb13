"""Planners on the model protocol: DESPOT and POMCP (numpy, and compiled on tabular models),
an exact solver for small models, bounds, default policies, and the episode runner.

Modules are imported on demand (``from popddl.solvers.despot import Despot``) so that
``import popddl.solvers`` stays cheap and never loads numba.
"""
