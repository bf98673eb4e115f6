cmake_minimum_required(VERSION 3.20)
project(flawforge VERSION 0.1.0 LANGUAGES CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
# Release is -O2, the optimisation every output and benchmark was checked
# with (CMake's default -O3 vectorises differently), without debug
# information: that makes objects, archives and test executables several
# times smaller and their links faster. FF_DEBUG_INFO=ON adds -g for gdb;
# GCC's code does not depend on -g, so the outputs are the same bits.
set(CMAKE_CXX_FLAGS_RELEASE "-O2 -DNDEBUG")
option(FF_DEBUG_INFO "Compile with debug information (-g)" OFF)
if(FF_DEBUG_INFO)
  add_compile_options(-g)
endif()

option(FF_WERROR "Treat warnings as errors (on in CI)" OFF)
option(FF_BUILD_TESTS "Build the GoogleTest suite" ON)
option(FF_BUILD_BENCH "Build the benchmarks in bench/" ON)
option(FF_BUILD_PYTHON "Build the Python package (python/, pybind11)" ON)
# FF_FUZZ=ON (clang only; scripts/fuzz configures it): every source is
# compiled with libFuzzer's coverage instrumentation and ASan + UBSan, and
# tests/fuzz/ builds one libFuzzer executable per parser of user input. The
# plain build compiles the same targets with a replay main instead, and CTest
# runs each over its seed corpus (so crashers found once stay fixed).
option(FF_FUZZ "Build the libFuzzer targets of tests/fuzz with clang" OFF)
if(FF_FUZZ)
  if(NOT CMAKE_CXX_COMPILER_ID STREQUAL "Clang")
    message(FATAL_ERROR "FF_FUZZ needs clang (configure with -DCMAKE_CXX_COMPILER=clang++)")
  endif()
  # -mavx2 -mfma -mavx512f: clang refuses (where GCC accepts) a call that
  # passes 8- or 16-lane vectors from a function compiled for AVX2 or AVX-512
  # (render's and ps's dispatched kernels) to a helper that is not, so this
  # build is compiled for CPUs with AVX-512F (scripts/fuzz checks).
  add_compile_options(-fsanitize=fuzzer-no-link -fsanitize=address,undefined
                      -fno-sanitize-recover=undefined -fno-omit-frame-pointer
                      -gline-tables-only -mavx2 -mfma -mavx512f)
  add_link_options(-fsanitize=address,undefined)
  set(FF_BUILD_TESTS OFF CACHE BOOL "" FORCE)
  set(FF_BUILD_BENCH OFF CACHE BOOL "" FORCE)
  set(FF_BUILD_PYTHON OFF CACHE BOOL "" FORCE)
endif()
set(FF_TEST_OPT "-O1" CACHE STRING "Optimisation of the test sources (the library keeps -O2)")

# GNU gold links the test executables (each takes the whole library) about
# five times faster than the default BFD linker; it comes with binutils.
option(FF_GOLD "Link with GNU gold (-fuse-ld=gold) when the toolchain has it" ON)
if(FF_GOLD)
  include(CheckLinkerFlag)
  check_linker_flag(CXX "-fuse-ld=gold" FF_HAVE_GOLD)
  if(FF_HAVE_GOLD)
    add_link_options(-fuse-ld=gold)
  endif()
endif()

find_program(CCACHE_PROGRAM ccache)
if(CCACHE_PROGRAM)
  set(CMAKE_CXX_COMPILER_LAUNCHER ${CCACHE_PROGRAM})
endif()

set(CMAKE_RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs)
find_package(yaml-cpp REQUIRED)
find_package(nlohmann_json 3 REQUIRED)
find_package(CLI11 REQUIRED)
find_package(SQLite3 REQUIRED)
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(Threads REQUIRED)
find_package(ZLIB REQUIRED)
find_package(JPEG REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(MATIO REQUIRED IMPORTED_TARGET matio)
# cpp-httplib (MIT): the review page's server (Debian builds it as a library).
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(assimp REQUIRED)
find_package(embree 3 REQUIRED)
find_package(NLopt REQUIRED)
# Open CASCADE (LGPL-2.1 with exception, linked dynamically): STEP and IGES
# import in geometry/cad_io.cc. Debian's config file sets no include
# directory on its targets; FF_OCCT_INCLUDE_DIR is added as SYSTEM. Its
# DataExchange targets refer to ApplicationFramework and Visualization ones
# (libocct-data-exchange-dev depends on their packages), so those are
# imported too; nothing links them.
find_package(OpenCASCADE REQUIRED COMPONENTS FoundationClasses ModelingData ModelingAlgorithms
             Visualization ApplicationFramework DataExchange)
set(FF_OCCT_INCLUDE_DIR ${OpenCASCADE_INCLUDE_DIR})
# What cad_io.cc (reading, sewing, meshing) and cad_io_test.cc (boxes,
# fillets, writing) call; the others come with these.
set(FF_OCCT_LIBS TKernel TKMath TKG3d TKGeomBase TKBRep TKTopAlgo TKShHealing TKPrim TKFillet
    TKMesh TKXSBase TKSTEPBase TKSTEP TKIGES)
# OpenMPI (Debian's): `mpirun -n N flawforge generate` (src/flawforge/cluster/),
# through its C interface: MPI_CXX_SKIP_MPICXX leaves out the deprecated C++
# bindings that <mpi.h> would otherwise pull into C++ code.
set(MPI_CXX_SKIP_MPICXX ON)
find_package(MPI REQUIRED COMPONENTS CXX)
# Debian's libtorch 1.13 (CPU); only src/flawforge/learn/ includes it.
find_package(Torch REQUIRED)

include(cmake/flawforge_helpers.cmake)

if(FF_BUILD_TESTS)
  enable_testing()
  find_package(GTest REQUIRED)
endif()

add_subdirectory(src/flawforge)
if(FF_BUILD_TESTS OR FF_FUZZ)
  add_subdirectory(tests/fuzz)
endif()
if(FF_BUILD_PYTHON)
  add_subdirectory(python)
endif()
# The installed C++ package, found and used by a project outside flawforge.
if(FF_BUILD_TESTS)
  add_test(NAME package COMMAND ${PROJECT_SOURCE_DIR}/tests/package/run ${CMAKE_BINARY_DIR}
                                ${CMAKE_BINARY_DIR}/test_tmp/package)
endif()
if(FF_BUILD_BENCH)
  find_package(benchmark QUIET)
  add_subdirectory(bench)
endif()
