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

# Two libraries, no Python in either, so each can be linked into a C++ daemon
# or test directly. slipd_core is the real-time core: kinematics, controller,
# state and traction estimators, governor, compensation, the Cycle, timer, CAN
# frame I/O, the drive link, the WIT stream and the real-time loop. slipd_sim
# is the simulation on top of it: friction surfaces, the plants, sensor models
# and the closed loops. Each has its own include directory and the core's
# targets see only the core's, so a core file that includes a simulation
# header does not compile (tests/core/test_layers.py checks the sources too).
set(SLIPD_CORE_SOURCES
  csrc/src/core/kinematics.cpp
  csrc/src/core/controller.cpp
  csrc/src/core/traction.cpp
  csrc/src/core/timer.cpp
  csrc/src/core/estimator.cpp
  csrc/src/core/governor.cpp
  csrc/src/core/compensation.cpp
  csrc/src/core/cycle.cpp
  csrc/src/core/frame_io.cpp
  csrc/src/core/drive_link.cpp
  csrc/src/core/cia402_link.cpp
  csrc/src/core/wit.cpp
  csrc/src/core/rt_loop.cpp)
set(SLIPD_SIM_SOURCES
  csrc/src/sim/friction.cpp
  csrc/src/sim/paper_plant.cpp
  csrc/src/sim/traction_plant.cpp
  csrc/src/sim/sensors.cpp
  csrc/src/sim/sim.cpp)
find_package(Threads REQUIRED)
# -fno-math-errno lets sqrt inline; it changes no result.
set(SLIPD_WARNINGS -Wall -Wextra -Wpedantic -fno-math-errno)

add_library(slipd_core STATIC ${SLIPD_CORE_SOURCES})
target_include_directories(slipd_core PUBLIC csrc/include/core)
target_link_libraries(slipd_core PUBLIC Eigen3::Eigen Threads::Threads)
target_compile_options(slipd_core PRIVATE ${SLIPD_WARNINGS})
target_compile_definitions(slipd_core PUBLIC EIGEN_MPL2_ONLY)

add_library(slipd_sim STATIC ${SLIPD_SIM_SOURCES})
target_include_directories(slipd_sim PUBLIC csrc/include/sim)
target_link_libraries(slipd_sim PUBLIC slipd_core)
target_compile_options(slipd_sim PRIVATE ${SLIPD_WARNINGS})

# The governor, the estimators and the cycle are ports of the Python references
# (tests/reference/) that must agree with them to rounding: no fused
# multiply-adds, so each operation rounds as in CPython (matters once someone
# builds with -march supporting FMA).
set_source_files_properties(csrc/src/core/governor.cpp csrc/src/core/estimator.cpp
  csrc/src/core/traction.cpp
  csrc/src/core/compensation.cpp
  csrc/src/core/cycle.cpp
  csrc/src/core/cia402_link.cpp
  csrc/src/core/rt_loop.cpp
  PROPERTIES COMPILE_OPTIONS -ffp-contract=off)

if(SKBUILD)
  find_package(pybind11 CONFIG REQUIRED)
  # The compiled core is a top-level module of its own, slipd_core: the bottom
  # layer that slipd, firmware_io and hil import.
  pybind11_add_module(slipd_core_ext MODULE
    csrc/bindings/module.cpp
    csrc/bindings/controller.cpp
    csrc/bindings/estimation.cpp
    csrc/bindings/governor.cpp
    csrc/bindings/timer.cpp
    csrc/bindings/cycle.cpp
    csrc/bindings/sim.cpp
    csrc/bindings/io.cpp
    csrc/bindings/drive_link.cpp
    csrc/bindings/rt_loop.cpp)
  set_target_properties(slipd_core_ext PROPERTIES OUTPUT_NAME slipd_core)
  target_link_libraries(slipd_core_ext PRIVATE slipd_sim)
  target_compile_definitions(slipd_core_ext PRIVATE SLIPD_VERSION="${PROJECT_VERSION}")
  install(TARGETS slipd_core_ext LIBRARY DESTINATION .)
endif()

if(SLIPD_BUILD_TESTS)
  # The same sources built with Eigen's run-time malloc guard and a counting
  # global operator new: the hot paths must not allocate.
  add_executable(slipd_alloc_check csrc/tests/alloc_check.cpp ${SLIPD_CORE_SOURCES}
    ${SLIPD_SIM_SOURCES})
  target_include_directories(slipd_alloc_check PRIVATE csrc/include/core csrc/include/sim)
  target_link_libraries(slipd_alloc_check PRIVATE Eigen3::Eigen Threads::Threads)
  target_compile_definitions(slipd_alloc_check PRIVATE EIGEN_RUNTIME_NO_MALLOC)
  # Keep eigen_assert live in this build so the no-malloc guard can fire.
  target_compile_options(slipd_alloc_check PRIVATE -UNDEBUG -O2)
endif()
