# Work-around for building against the PyPI ROS 2 wheels (ros-*-*.whl).
#
# The wheels' exported CMake targets (e.g. std_msgs::std_msgs__rosidl_generator_py)
# carry INTERFACE_INCLUDE_DIRECTORIES of the wheel builder's interpreter:
#   /opt/python/cp311-cp311/include/python3.11
#   /opt/python/cp311-cp311/lib/python3.11/site-packages/numpy/_core/include
# CMake refuses to generate when an imported target names a non-existent
# include directory. We rewrite such entries, in memory only, to the include
# directories of the Python that this build uses (Python3_EXECUTABLE).
#
# Only entries that do not exist AND look like a Python or NumPy include dir
# are touched, so on a regular ROS 2 install this is a no-op. Nothing outside
# the build directory is modified.

function(_activeclass_rewrite_python_includes)
  get_directory_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" IMPORTED_TARGETS)
  set(_fixed "")
  foreach(_tgt IN LISTS _targets)
    foreach(_prop INTERFACE_INCLUDE_DIRECTORIES INTERFACE_SYSTEM_INCLUDE_DIRECTORIES)
      get_target_property(_dirs ${_tgt} ${_prop})
      if(NOT _dirs)
        continue()
      endif()
      set(_new "")
      set(_changed FALSE)
      foreach(_d IN LISTS _dirs)
        if(_d MATCHES "\\$<" OR EXISTS "${_d}")
          list(APPEND _new "${_d}")
        elseif(_d MATCHES "/include/python3\\.[0-9]+$")
          list(APPEND _new ${Python3_INCLUDE_DIRS})
          set(_changed TRUE)
        elseif(_d MATCHES "/numpy/(_core|core)/include$")
          list(APPEND _new ${Python3_NumPy_INCLUDE_DIRS})
          set(_changed TRUE)
        else()
          list(APPEND _new "${_d}")
        endif()
      endforeach()
      if(_changed)
        list(REMOVE_DUPLICATES _new)
        set_target_properties(${_tgt} PROPERTIES ${_prop} "${_new}")
        list(APPEND _fixed ${_tgt})
      endif()
    endforeach()
  endforeach()
  if(_fixed)
    list(REMOVE_DUPLICATES _fixed)
    list(LENGTH _fixed _n)
    message(STATUS "activeclass_msgs: rewrote stale Python/NumPy include dirs of "
      "${_n} imported target(s) to ${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endif()
endfunction()

# Call once, early (after find_package of the message dependencies). The
# actual rewrite is deferred to the end of the top-level CMakeLists.txt, so
# targets imported later (e.g. by rosidl_generate_interfaces) are covered too.
macro(activeclass_fix_imported_python_includes)
  # Same lookup as rosidl_generator_py; honours -DPython3_EXECUTABLE=...
  cmake_policy(SET CMP0094 NEW)
  set(Python3_FIND_UNVERSIONED_NAMES FIRST)
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development.Module NumPy)
  cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}"
    CALL _activeclass_rewrite_python_includes)
endmacro()
