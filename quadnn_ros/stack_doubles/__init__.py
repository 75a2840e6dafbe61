"""Test doubles of flight stacks: what the simulator runs in place of a flight controller.

A test double takes the stack's real messages over the stack's real transport and applies the
stack's documented behaviour from the vehicle profile; it is not the stack (not PX4 SITL, not
the Crazyflie firmware). ``px4`` runs in the sim node (px4_msgs over DDS); ``mavlink_autopilot``
and ``crazyflie_firmware`` in :func:`quadnn_core.sim.simulate`'s loop (``loop.DoubleLoop``).
"""
