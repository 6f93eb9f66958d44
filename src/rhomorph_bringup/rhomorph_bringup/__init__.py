"""Bringup of a RhoMorph fleet: configuration files, launch files, the process-based bringup, recording and analysis tools."""
