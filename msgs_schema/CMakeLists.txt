cmake_minimum_required(VERSION 3.21)  # 3.21: IMPORTED_TARGETS property
project(msgs_schema NONE)

# Interfaces of the active-blade closed loop (see README.md next to this file).
# Built with the pip-installed ROS 2 Jazzy tooling by tools/setup_ros.sh.
enable_language(C CXX)
if(NOT CMAKE_CXX_STANDARD)
  set(CMAKE_CXX_STANDARD 17)
endif()

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SensorVoltages.msg"
  "msg/Disturbance.msg"
  "msg/ActuatorCommand.msg"
  "msg/ModalEstimate.msg"
  "msg/PlantState.msg"
  "msg/OperatorRequest.msg"
  DEPENDENCIES std_msgs builtin_interfaces
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()

# The PyPI ROS 2 wheels export include directories of the machine they were built on
# (e.g. /opt/python/cp311-cp311/include/python3.11) in their *__rosidl_generator_py targets;
# CMake rejects non-existent INTERFACE_INCLUDE_DIRECTORIES at generate time. Drop every such
# directory from the imported targets (our own targets get the real Python and NumPy include
# directories from FindPython3).
get_property(_blade_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt IN LISTS _blade_imported)
  get_target_property(_dirs ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
  if(NOT _dirs)
    continue()
  endif()
  set(_kept "")
  set(_dropped FALSE)
  foreach(_dir IN LISTS _dirs)
    if(IS_ABSOLUTE "${_dir}" AND NOT _dir MATCHES "^\\$<" AND NOT EXISTS "${_dir}")
      set(_dropped TRUE)
    else()
      list(APPEND _kept "${_dir}")
    endif()
  endforeach()
  if(_dropped)
    message(STATUS "msgs_schema: dropped non-existent include dirs of ${_tgt}")
    set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
  endif()
endforeach()
