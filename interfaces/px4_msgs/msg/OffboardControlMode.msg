# PX4 v1.16 OffboardControlMode (unversioned; topic /fmu/in/offboard_control_mode).
# Offboard heartbeat: the first true flag (position > ... > direct_actuator) picks the setpoint.

uint64 timestamp            # [us] time since system start

bool position
bool velocity
bool acceleration
bool attitude
bool body_rate
bool thrust_and_torque
bool direct_actuator
