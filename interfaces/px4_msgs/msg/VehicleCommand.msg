# PX4 v1.16 VehicleCommand (MESSAGE_VERSION 0; topic /fmu/in/vehicle_command).
# MAVLink COMMAND_LONG / COMMAND_INT; only the constants quadnn uses are listed (constants do
# not enter the wire layout).

uint32 MESSAGE_VERSION = 0

uint64 timestamp            # [us] time since system start

uint16 VEHICLE_CMD_DO_SET_MODE = 176            # param1 = 1 (custom), param2 = main mode
uint16 VEHICLE_CMD_COMPONENT_ARM_DISARM = 400   # param1 = 1 arm, 0 disarm

int8 ARMING_ACTION_DISARM = 0
int8 ARMING_ACTION_ARM = 1

uint8 ORB_QUEUE_LENGTH = 8

float32 param1
float32 param2
float32 param3
float32 param4
float64 param5
float64 param6
float32 param7
uint32 command              # command id (VEHICLE_CMD_*)
uint8 target_system
uint8 target_component      # 0 = all components
uint8 source_system
uint16 source_component
uint8 confirmation          # 0 = first transmission
bool from_external

uint16 COMPONENT_MODE_EXECUTOR_START = 1000
