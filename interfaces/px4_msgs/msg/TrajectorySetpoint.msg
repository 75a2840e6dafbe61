# PX4 v1.16 TrajectorySetpoint (MESSAGE_VERSION 0; topic /fmu/in/trajectory_setpoint).
# Local NED; NaN leaves a quantity uncontrolled.

uint32 MESSAGE_VERSION = 0

uint64 timestamp            # [us] time since system start

float32[3] position         # [m] NED
float32[3] velocity         # [m/s] NED
float32[3] acceleration     # [m/s^2] NED
float32[3] jerk             # [m/s^3] NED (logged only)

float32 yaw                 # [rad] desired yaw, -pi..pi
float32 yawspeed            # [rad/s] yaw rate about NED z
