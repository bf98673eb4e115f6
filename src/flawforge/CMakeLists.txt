# The flawforge library: every module's .cc except tests and the executable.
file(GLOB_RECURSE FF_LIB_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
list(FILTER FF_LIB_SRCS EXCLUDE REGEX "_test\\.cc$")
list(FILTER FF_LIB_SRCS EXCLUDE REGEX "/exe/")
# learn/ is the only module that includes libtorch; it is a library of its own
# so that no other source compiles against torch's headers and the tests of
# other modules do not link it. The project as a whole still needs libtorch
# (find_package(Torch REQUIRED) in the top-level CMakeLists.txt; the
# executable links flawforge::learn).
list(FILTER FF_LIB_SRCS EXCLUDE REGEX "/learn/")
# Developer aid: leave out sources matching a regex (e.g. work in progress).
set(FF_EXCLUDE_SRCS "" CACHE STRING "Regex of sources to leave out of the build")
if(FF_EXCLUDE_SRCS)
  list(FILTER FF_LIB_SRCS EXCLUDE REGEX "${FF_EXCLUDE_SRCS}")
endif()

configure_file(version.h.in ${PROJECT_BINARY_DIR}/src/flawforge/version.h @ONLY)

ff_library(flawforge_lib
  SRCS ${FF_LIB_SRCS}
  DEPS ${OpenCV_LIBS} yaml-cpp nlohmann_json::nlohmann_json SQLite::SQLite3 OpenSSL::Crypto
       Threads::Threads ZLIB::ZLIB PkgConfig::MATIO Eigen3::Eigen assimp::assimp embree NLopt::nlopt)

# The SIMD lanes of render/bsdf_lanes.h: without errno, GCC turns its lane
# loop of __builtin_sqrtf into one vsqrtps of the vector's width (nothing in
# these files reads errno after a math call; the roots are IEEE's either way).
# The files split out of integrator.cc and bsdfs.cc keep the flag too, so that
# their code is compiled as it was.
set_source_files_properties(render/integrator.cc render/integrator_path.cc render/integrator_simd.cc
                            render/bsdfs.cc render/material.cc render/bsdf_test.cc
                            PROPERTIES COMPILE_OPTIONS -fno-math-errno)

# Generators, defect models and writers register themselves from static
# initialisers, so the whole archive must be linked.
add_library(flawforge::lib INTERFACE IMPORTED GLOBAL)
target_link_libraries(flawforge::lib INTERFACE "$<LINK_LIBRARY:WHOLE_ARCHIVE,flawforge_lib>")

# libtorch users: learn/ (models, training, feature extraction).
file(GLOB_RECURSE FF_LEARN_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/learn/*.cc)
list(FILTER FF_LEARN_SRCS EXCLUDE REGEX "_test\\.cc$")
if(FF_EXCLUDE_SRCS)
  list(FILTER FF_LEARN_SRCS EXCLUDE REGEX "${FF_EXCLUDE_SRCS}")
endif()
if(FF_LEARN_SRCS)
  ff_library(flawforge_learn SRCS ${FF_LEARN_SRCS} DEPS flawforge::lib ${TORCH_LIBRARIES})
  # Torch's headers are not warning-clean under our flags.
  target_include_directories(flawforge_learn SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
  target_compile_options(flawforge_learn PRIVATE -Wno-old-style-cast -Wno-shadow -Wno-pedantic
                                                 -Wno-unused-parameter -Wno-cast-align)
  add_library(flawforge::learn INTERFACE IMPORTED GLOBAL)
  target_link_libraries(flawforge::learn INTERFACE "$<LINK_LIBRARY:WHOLE_ARCHIVE,flawforge_learn>"
                                                   flawforge::lib ${TORCH_LIBRARIES})
  target_include_directories(flawforge::learn SYSTEM INTERFACE ${TORCH_INCLUDE_DIRS})
else()
  add_library(flawforge::learn INTERFACE IMPORTED GLOBAL)
  target_link_libraries(flawforge::learn INTERFACE flawforge::lib)
endif()

file(GLOB FF_EXE_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/exe/*.cc)
list(FILTER FF_EXE_SRCS EXCLUDE REGEX "_test\\.cc$")
add_executable(flawforge ${FF_EXE_SRCS})
ff_target_defaults(flawforge)
target_link_libraries(flawforge PRIVATE flawforge::learn CLI11::CLI11)

# One test target per *_test.cc.
file(GLOB_RECURSE FF_TEST_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_test.cc)
if(FF_EXCLUDE_SRCS)
  list(FILTER FF_TEST_SRCS EXCLUDE REGEX "${FF_EXCLUDE_SRCS}")
endif()
foreach(test_src ${FF_TEST_SRCS})
  get_filename_component(test_name ${test_src} NAME_WE)
  if(test_src MATCHES "/learn/")
    ff_test(${test_name} SRCS ${test_src} DEPS flawforge::learn)
  else()
    ff_test(${test_name} SRCS ${test_src} DEPS flawforge::lib)
  endif()
  if(TARGET ${test_name})
    add_dependencies(${test_name} flawforge)
  endif()
endforeach()
