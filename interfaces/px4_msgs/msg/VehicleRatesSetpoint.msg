# PX4 v1.16 VehicleRatesSetpoint (MESSAGE_VERSION 0; topic /fmu/in/vehicle_rates_setpoint).

uint32 MESSAGE_VERSION = 0

uint64 timestamp            # [us] time since system start

float32 roll                # [rad/s] body (FRD) roll rate setpoint
float32 pitch               # [rad/s] body (FRD) pitch rate setpoint
float32 yaw                 # [rad/s] body (FRD) yaw rate setpoint

float32[3] thrust_body      # [-1, 1] normalised thrust, body FRD (multicopter: [2] = -collective)

bool reset_integral         # reset the rate controller's integrals
