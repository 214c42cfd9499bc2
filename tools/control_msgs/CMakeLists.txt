# Test stand-in for control_msgs (see package.xml), built with the rosidl wheels from PyPI by
# tools/build_control_msgs.py: cmake -DARMANGLE_PYTHON_INCLUDE_DIRS=... (this Python's and numpy's headers).
cmake_minimum_required(VERSION 3.16)
project(control_msgs C CXX)

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(action_msgs REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)
find_package(trajectory_msgs REQUIRED)

# The message wheels' exported Python targets name the include folders of the machine that built the wheels
# (/opt/python/...); point every one of them at this interpreter's and numpy's headers instead.
if(ARMANGLE_PYTHON_INCLUDE_DIRS)
  get_directory_property(_imported IMPORTED_TARGETS)
  foreach(_target IN LISTS _imported)
    if(_target MATCHES "__rosidl_generator_py$")
      set_target_properties(${_target} PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${ARMANGLE_PYTHON_INCLUDE_DIRS}")
    endif()
  endforeach()
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  "msg/JointTolerance.msg"
  "msg/JointComponentTolerance.msg"
  "action/FollowJointTrajectory.action"
  DEPENDENCIES action_msgs builtin_interfaces std_msgs trajectory_msgs
)

ament_export_dependencies(rosidl_default_runtime)
ament_package()
