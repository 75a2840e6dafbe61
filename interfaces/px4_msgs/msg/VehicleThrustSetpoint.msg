# PX4 v1.16 VehicleThrustSetpoint (unversioned; topic /fmu/in/vehicle_thrust_setpoint).

uint64 timestamp            # [us] time since system start
uint64 timestamp_sample     # [us] timestamp of the sample this setpoint is based on

float32[3] xyz              # [-1, 1] normalised thrust along body FRD x, y, z (NaN stops the motors)
