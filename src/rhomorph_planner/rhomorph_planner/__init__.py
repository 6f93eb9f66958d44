"""Reconfiguration planner for RhoMorph fleets: Algorithm 1 (morphpivoting) as an action server, and its client."""
