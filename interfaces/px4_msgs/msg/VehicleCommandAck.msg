# PX4 v1.16 VehicleCommandAck (MESSAGE_VERSION 0; topic /fmu/out/vehicle_command_ack).
# MAVLink COMMAND_ACK.

uint32 MESSAGE_VERSION = 0

uint64 timestamp            # [us] time since system start

# result (MAVLink MAV_RESULT)
uint8 VEHICLE_CMD_RESULT_ACCEPTED = 0
uint8 VEHICLE_CMD_RESULT_TEMPORARILY_REJECTED = 1
uint8 VEHICLE_CMD_RESULT_DENIED = 2
uint8 VEHICLE_CMD_RESULT_UNSUPPORTED = 3
uint8 VEHICLE_CMD_RESULT_FAILED = 4
uint8 VEHICLE_CMD_RESULT_IN_PROGRESS = 5
uint8 VEHICLE_CMD_RESULT_CANCELLED = 6

uint8 ORB_QUEUE_LENGTH = 4

uint32 command              # the command acknowledged
uint8 result                # VEHICLE_CMD_RESULT_*
uint8 result_param1         # reason for a denial, or progress [%]
int32 result_param2
uint8 target_system
uint16 target_component

bool from_external
