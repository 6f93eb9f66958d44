"""RhoMorph kinematics: module geometry, kinematic tree, loop constraints, IK, mechanics (no rclpy)."""
