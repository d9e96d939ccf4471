"""Stage 3, the agents: the method registry, the environment stack a method sees, the Delay-Aware
Encoders, the safety controller, the MPC, scripted policies and the fast SAC.
"""
