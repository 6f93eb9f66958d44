"""Kinematic model of RhoMorph modules: geometry, kinematic tree, loop constraints, morph IK, mechanics; and the kinematics node."""
