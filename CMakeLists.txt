cmake_minimum_required(VERSION 3.16)
project(roadcalc_ros C CXX)

find_package(ament_cmake REQUIRED)
find_package(ament_cmake_python REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(std_msgs REQUIRED)
find_package(geometry_msgs REQUIRED)

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/SpindleState.msg"
  "msg/RoadProfile.msg"
  "msg/WrenchWindow.msg"
  "msg/SpindleStateWindow.msg"
  "msg/RoadProfileWindow.msg"
  DEPENDENCIES std_msgs
)

# The ROS 2 Kilted PyPI wheels export the include directory of the machine that built them
# (/opt/python/cp3XX-.../include/python3.X). CMake refuses imported targets whose include
# directories do not exist, so swap those entries for this machine's Python and NumPy headers.
find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
get_property(_imported DIRECTORY PROPERTY IMPORTED_TARGETS)
foreach(_tgt IN LISTS _imported)
  get_target_property(_inc ${_tgt} INTERFACE_INCLUDE_DIRECTORIES)
  if(_inc AND "${_inc}" MATCHES "/opt/python/")
    list(FILTER _inc EXCLUDE REGEX "^/opt/python/")
    list(APPEND _inc ${Python3_INCLUDE_DIRS} ${Python3_NumPy_INCLUDE_DIRS})
    set_target_properties(${_tgt} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_inc}")
  endif()
endforeach()

# Python package: same name as the ROS package, so merge it with the generated msg/ package
# (the generated roadcalc_ros/__init__.py is empty; ours replaces it).
# Our subpackages (core, io, nodes, cli) are replaced whole: a module moved or removed in the
# sources must not linger in the install (the generated msg/ package is left alone).
file(GLOB _rc_subpackages LIST_DIRECTORIES true RELATIVE ${CMAKE_CURRENT_SOURCE_DIR}/${PROJECT_NAME}
  ${CMAKE_CURRENT_SOURCE_DIR}/${PROJECT_NAME}/*)
foreach(_sub IN LISTS _rc_subpackages)
  if(IS_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/${PROJECT_NAME}/${_sub} AND NOT _sub STREQUAL "__pycache__")
    install(CODE "file(REMOVE_RECURSE \"\$ENV{DESTDIR}\${CMAKE_INSTALL_PREFIX}/${PYTHON_INSTALL_DIR}/${PROJECT_NAME}/${_sub}\")")
  endif()
endforeach()
install(DIRECTORY ${PROJECT_NAME}/ DESTINATION ${PYTHON_INSTALL_DIR}/${PROJECT_NAME}
  FILES_MATCHING PATTERN "*.py" PATTERN "__pycache__" EXCLUDE)

# Executables for `ros2 run roadcalc_ros <exe>` (lib/<pkg>/<exe>) and the `roadcalc` command.
# The launchers name this build's interpreter, so they work from a venv without PATH tricks.
set(RC_EXECUTABLES replay_node vehicle_node inversion_node recorder_node batcher_node pipeline)
foreach(_exe IN LISTS RC_EXECUTABLES)
  set(RC_ENTRY "roadcalc_ros.nodes.entry:${_exe}")
  configure_file(scripts/launcher.py.in ${CMAKE_CURRENT_BINARY_DIR}/launchers/${_exe} @ONLY)
  install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/launchers/${_exe} DESTINATION lib/${PROJECT_NAME})
endforeach()
set(RC_ENTRY "roadcalc_ros.cli:main")
configure_file(scripts/launcher.py.in ${CMAKE_CURRENT_BINARY_DIR}/launchers/roadcalc @ONLY)
install(PROGRAMS ${CMAKE_CURRENT_BINARY_DIR}/launchers/roadcalc DESTINATION bin)

install(DIRECTORY config/ DESTINATION share/${PROJECT_NAME}/config)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
