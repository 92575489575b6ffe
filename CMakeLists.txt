cmake_minimum_required(VERSION 3.18)
# One version source: pyproject.toml. scikit-build-core passes it in; a plain
# CMake build (the C++ allocation check) reads it from the file.
if(NOT DEFINED SKBUILD_PROJECT_NAME)
  set(SKBUILD_PROJECT_NAME slipd)
  file(STRINGS "${CMAKE_CURRENT_SOURCE_DIR}/pyproject.toml" _slipd_version_line
       REGEX "^version = \"[0-9.]+\"")
  string(REGEX REPLACE "^version = \"([0-9.]+)\"" "\\1" SKBUILD_PROJECT_VERSION
         "${_slipd_version_line}")
endif()
project(${SKBUILD_PROJECT_NAME} VERSION ${SKBUILD_PROJECT_VERSION} LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()

option(SLIPD_BUILD_TESTS "Build the C++ allocation check" OFF)

# scikit-build-core puts only site-packages on CMAKE_PREFIX_PATH; the
# cmeel-eigen wheel installs under site-packages/cmeel.prefix. Ask Python where
# that is; a system Eigen still wins if the prefix is absent.
find_package(Python COMPONENTS Interpreter Development.Module REQUIRED)
execute_process(
  COMMAND "${Python_EXECUTABLE}" -m cmeel cmake
  OUTPUT_VARIABLE SLIPD_CMEEL_PREFIX
  OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET
  RESULT_VARIABLE SLIPD_CMEEL_RESULT)
if(SLIPD_CMEEL_RESULT EQUAL 0 AND SLIPD_CMEEL_PREFIX)
  list(APPEND CMAKE_PREFIX_PATH "${SLIPD_CMEEL_PREFIX}")
endif()
find_package(Eigen3 3.4 CONFIG REQUIRED)
message(STATUS "slipd: Eigen ${Eigen3_VERSION} from ${Eigen3_DIR}")

# Core library: the controller, plants, sensors, simulator, timer, state and
# traction estimators and reference governor. No Python in here, so it can be linked into a C++
# daemon or test directly.
add_library(slipd_core STATIC
  csrc/src/kinematics.cpp
  csrc/src/controller.cpp
  csrc/src/friction.cpp
  csrc/src/paper_plant.cpp
  csrc/src/traction_plant.cpp
  csrc/src/traction.cpp
  csrc/src/sensors.cpp
  csrc/src/sim.cpp
  csrc/src/timer.cpp
  csrc/src/estimator.cpp
  csrc/src/governor.cpp
  csrc/src/compensation.cpp
  csrc/src/cycle.cpp
  csrc/src/frame_io.cpp
  csrc/src/drive_link.cpp
  csrc/src/wit.cpp
  csrc/src/rt_loop.cpp)
target_include_directories(slipd_core PUBLIC csrc/include)
find_package(Threads REQUIRED)
target_link_libraries(slipd_core PUBLIC Eigen3::Eigen Threads::Threads)
# -fno-math-errno lets sqrt inline; it changes no result.
target_compile_options(slipd_core PRIVATE -Wall -Wextra -Wpedantic -fno-math-errno)
target_compile_definitions(slipd_core PUBLIC EIGEN_MPL2_ONLY)
# The governor, the estimators and the cycle are ports of slipd/governor.py,
# slipd/estimation.py, slipd/traction.py and slipd/loop.py (the cycle and the RtLoop) that must agree with them to
# rounding: no fused multiply-adds, so each operation rounds as in CPython
# (matters once someone builds with -march supporting FMA).
set_source_files_properties(csrc/src/governor.cpp csrc/src/estimator.cpp csrc/src/traction.cpp
  csrc/src/compensation.cpp
  csrc/src/cycle.cpp
  csrc/src/rt_loop.cpp
  PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

if(SKBUILD)
  find_package(pybind11 CONFIG REQUIRED)
  pybind11_add_module(_core MODULE csrc/bindings/module.cpp csrc/bindings/rt_loop.cpp)
  target_link_libraries(_core PRIVATE slipd_core)
  target_compile_definitions(_core PRIVATE SLIPD_VERSION="${PROJECT_VERSION}")
  install(TARGETS _core LIBRARY DESTINATION slipd)
endif()

if(SLIPD_BUILD_TESTS)
  # The same sources built with Eigen's run-time malloc guard and a counting
  # global operator new: the hot paths must not allocate.
  add_executable(slipd_alloc_check csrc/tests/alloc_check.cpp
    csrc/src/kinematics.cpp csrc/src/controller.cpp csrc/src/friction.cpp
    csrc/src/paper_plant.cpp csrc/src/traction_plant.cpp csrc/src/sensors.cpp
    csrc/src/sim.cpp csrc/src/timer.cpp csrc/src/estimator.cpp csrc/src/governor.cpp
    csrc/src/traction.cpp csrc/src/compensation.cpp csrc/src/cycle.cpp
    csrc/src/frame_io.cpp csrc/src/drive_link.cpp csrc/src/wit.cpp csrc/src/rt_loop.cpp)
  target_include_directories(slipd_alloc_check PRIVATE csrc/include)
  target_link_libraries(slipd_alloc_check PRIVATE Eigen3::Eigen Threads::Threads)
  target_compile_definitions(slipd_alloc_check PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  # Keep eigen_assert live in this build so the no-malloc guard can fire.
  target_compile_options(slipd_alloc_check PRIVATE -UNDEBUG -O2)
endif()
