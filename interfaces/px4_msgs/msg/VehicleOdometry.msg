# PX4 v1.16 VehicleOdometry (MESSAGE_VERSION 0; topics /fmu/out/vehicle_odometry,
# /fmu/in/vehicle_mocap_odometry, /fmu/in/vehicle_visual_odometry).

uint32 MESSAGE_VERSION = 0

uint64 timestamp            # [us] time since system start
uint64 timestamp_sample     # [us]

uint8 POSE_FRAME_UNKNOWN = 0
uint8 POSE_FRAME_NED = 1
uint8 POSE_FRAME_FRD = 2
uint8 pose_frame

float32[3] position         # [m] in pose_frame (NaN: unknown)
float32[4] q                # [w, x, y, z] body FRD -> pose_frame (first NaN: unknown)

uint8 VELOCITY_FRAME_UNKNOWN = 0
uint8 VELOCITY_FRAME_NED = 1
uint8 VELOCITY_FRAME_FRD = 2
uint8 VELOCITY_FRAME_BODY_FRD = 3
uint8 velocity_frame

float32[3] velocity         # [m/s] in velocity_frame (NaN: unknown)
float32[3] angular_velocity # [rad/s] body FRD

float32[3] position_variance     # [m^2]
float32[3] orientation_variance  # [rad^2]
float32[3] velocity_variance     # [m^2/s^2]

uint8 reset_counter
int8 quality
