"""MuJoCo walker with an FSM impedance-controlled prosthetic knee, and virtual patients.

Importing `sim` or `plant.types` does not load MuJoCo; the physics lives in submodules.
"""
