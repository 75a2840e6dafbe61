cmake_minimum_required(VERSION 3.16)
project(px4_msgs)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)

# Listed, not globbed: the set is part of the interface (test/test_px4_msgs.py checks it).
set(MSG_FILES
  msg/OffboardControlMode.msg
  msg/TrajectorySetpoint.msg
  msg/VehicleCommand.msg
  msg/VehicleCommandAck.msg
  msg/VehicleOdometry.msg
  msg/VehicleRatesSetpoint.msg
  msg/VehicleStatus.msg
  msg/VehicleThrustSetpoint.msg
  msg/VehicleTorqueSetpoint.msg
)
rosidl_generate_interfaces(${PROJECT_NAME} ${MSG_FILES})

ament_export_dependencies(rosidl_default_runtime)
ament_package()
