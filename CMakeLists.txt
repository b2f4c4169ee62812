cmake_minimum_required(VERSION 3.18...3.31)
project(octofuse LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# OctoMap's insertion code is header templates compiled into our module: build it at -O3.
set(CMAKE_CXX_FLAGS_RELEASE "-O3 -DNDEBUG")

find_package(octomap REQUIRED)  # Debian 1.9.7: targets octomap / octomath, no namespace
find_package(Threads REQUIRED)
find_package(Python REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

add_library(octofuse_core STATIC
  # the map's façade and its inserts
  cpp/octofuse/occupancy_map.cpp
  cpp/octofuse/insert.cpp
  cpp/octofuse/util/parallel.cpp
  cpp/octofuse/util/key_box.cpp
  # stage 1: measurements -> rays (one ray source per sensor kind)
  cpp/octofuse/rays/key_space.cpp
  cpp/octofuse/rays/cloud.cpp
  cpp/octofuse/rays/depth_image.cpp
  cpp/octofuse/rays/scan.cpp
  cpp/octofuse/rays/finish.cpp
  cpp/octofuse/rays/colors.cpp
  # stage 2: rays -> update set (one integrator per measurement model, and projective)
  cpp/octofuse/integrate/constant.cpp
  cpp/octofuse/integrate/dense_trace.cpp
  cpp/octofuse/integrate/range_model.cpp
  cpp/octofuse/integrate/projective.cpp
  cpp/octofuse/integrate/projective_scan.cpp
  cpp/octofuse/integrate/server_insert.cpp
  # stage 3: update set -> tree (sharded commit), tree kinds and files
  cpp/octofuse/tree/sharded_update.cpp
  cpp/octofuse/tree/color.cpp
  cpp/octofuse/tree/stamped.cpp
  cpp/octofuse/tree/tree_io.cpp
  # operations on trees: regions, combining, multi-resolution, unknown space
  cpp/octofuse/ops/regions.cpp
  cpp/octofuse/ops/combine.cpp
  cpp/octofuse/ops/unknown.cpp
  cpp/octofuse/ops/multires.cpp)
target_include_directories(octofuse_core PUBLIC cpp ${OCTOMAP_INCLUDE_DIRS})
# distance maps with OctoMap's DynamicEDT3D (Debian: libdynamicedt3d-dev), optional
find_package(dynamicEDT3D CONFIG QUIET PATHS /usr/share/dynamicEDT3D)
if(dynamicEDT3D_FOUND)
  target_sources(octofuse_core PRIVATE cpp/octofuse/ops/distance.cpp)
  target_compile_definitions(octofuse_core PUBLIC OCTOFUSE_HAVE_EDT)
  target_include_directories(octofuse_core PUBLIC ${DYNAMICEDT3D_INCLUDE_DIRS})
  target_link_libraries(octofuse_core PUBLIC ${DYNAMICEDT3D_LIBRARIES})
else()
  message(STATUS "libdynamicedt3d not found: octofuse is built without distance maps")
endif()
target_link_libraries(octofuse_core PUBLIC ${OCTOMAP_LIBRARIES} Threads::Threads)
set_target_properties(octofuse_core PROPERTIES POSITION_INDEPENDENT_CODE ON)
# Back-projection must give the same floats as the same formula in numpy: no fused multiply-add.
target_compile_options(octofuse_core PRIVATE -ffp-contract=off -Wall -Wextra)

pybind11_add_module(_core MODULE cpp/bindings.cpp)
target_link_libraries(_core PRIVATE octofuse_core)

# AddressSanitizer + UndefinedBehaviorSanitizer for the core and the binding (OctoMap's
# insertion templates are compiled into them; liboctomap.so itself is not instrumented).
# scripts/sanitize.sh builds this into its own venv and runs the tests with libasan preloaded.
option(OCTOFUSE_SANITIZE "Build the core with AddressSanitizer and UBSan" OFF)
if(OCTOFUSE_SANITIZE)
  set(OCTOFUSE_SANITIZE_FLAGS -fsanitize=address,undefined -fno-sanitize-recover=undefined
      -fno-omit-frame-pointer -g)
  foreach(target octofuse_core _core)
    target_compile_options(${target} PRIVATE ${OCTOFUSE_SANITIZE_FLAGS})
    target_link_options(${target} PRIVATE -fsanitize=address,undefined)
  endforeach()
endif()
install(TARGETS _core LIBRARY DESTINATION octofuse)
