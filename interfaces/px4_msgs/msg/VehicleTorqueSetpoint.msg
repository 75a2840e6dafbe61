# PX4 v1.16 VehicleTorqueSetpoint (unversioned; topic /fmu/in/vehicle_torque_setpoint).

uint64 timestamp            # [us] time since system start
uint64 timestamp_sample     # [us] timestamp of the sample this setpoint is based on

float32[3] xyz              # [-1, 1] normalised torque about body FRD x, y, z
