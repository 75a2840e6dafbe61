"""Test doubles of flight stacks: what the sim node runs in place of a flight controller.

A test double takes the stack's real messages over the stack's real transport and applies the
stack's documented behaviour from the vehicle profile; it is not the stack (not PX4 SITL).
"""
