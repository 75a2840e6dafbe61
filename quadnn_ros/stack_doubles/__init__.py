"""Test doubles of flight stacks: the real messages and transport, the stack's documented
behaviour from the vehicle profile, feeding the simulator. Not a replacement for SITL."""
