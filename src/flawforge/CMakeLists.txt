# The modules, bottom-up: each may use what it names after DEPS and everything
# below those; an include against that is a build error (ff_module in
# cmake/flawforge_helpers.cmake; docs/architecture.md draws the layers).
set(FF_EXCLUDE_SRCS "" CACHE STRING "Regex of sources to leave out of the build")
set(FF_EXTERNAL ${OpenCV_LIBS} yaml-cpp nlohmann_json::nlohmann_json SQLite::SQLite3
    OpenSSL::Crypto Threads::Threads ZLIB::ZLIB JPEG::JPEG PkgConfig::MATIO Eigen3::Eigen assimp::assimp
    embree NLopt::nlopt)
set(FF_MODULES "")
ff_module(util             util             EXTERNAL ${FF_EXTERNAL})
ff_module(image            image            DEPS util)
ff_module(recipe           recipe           DEPS util)
ff_module(metrics          metrics          DEPS image)
ff_module(report           report           DEPS metrics)
ff_module(geometry         geometry         DEPS image recipe EXTERNAL ${FF_OCCT_LIBS})
# Open CASCADE's headers are not warning-clean under our flags. Only
# geometry/cad_io.cc and its test include them (cad_io.h does not), so the
# other modules compile without them.
target_include_directories(ff_geometry SYSTEM PRIVATE ${FF_OCCT_INCLUDE_DIR})
ff_module(render           render           DEPS geometry)
ff_module(ps               ps               DEPS render)
ff_module(dataset          dataset          DEPS image recipe)
ff_module(photo            photo            DEPS dataset)
ff_module(routes_surface   routes/surface   DEPS photo)
ff_module(routes_baselines routes/baselines DEPS photo)
ff_module(routes_optical   routes/optical   DEPS ps dataset)
ff_module(pipeline         pipeline         DEPS dataset report ps)
ff_module(design           design           DEPS pipeline)
ff_module(fit              fit              DEPS pipeline routes_surface render)
ff_module(review           review           DEPS pipeline EXTERNAL PkgConfig::HTTPLIB)
# cluster/ is the only module that includes <mpi.h>: it compiles with MPI's
# flags, and what links it links MPI without them (LINK_ONLY), so that no
# other source is compiled against MPI's headers and definitions.
ff_module(cluster          cluster          DEPS pipeline EXTERNAL $<LINK_ONLY:MPI::MPI_CXX>)
target_link_libraries(ff_cluster PRIVATE MPI::MPI_CXX)
# learn/ is the only module that includes libtorch, so that no other source
# compiles against torch's headers and the tests of other modules do not link
# it; the project as a whole still needs libtorch (the executable links learn).
ff_module(learn            learn            DEPS dataset report EXTERNAL ${TORCH_LIBRARIES})
# Torch's headers are not warning-clean under our flags.
target_include_directories(ff_learn SYSTEM PUBLIC ${TORCH_INCLUDE_DIRS})
target_compile_options(ff_learn PRIVATE -Wno-old-style-cast -Wno-shadow -Wno-pedantic
                                        -Wno-unused-parameter -Wno-cast-align)
# Route 3 samples through learn/diffusion.h (no torch in its headers), so it
# is linked with learn, not with the other routes.
ff_module(routes_generative routes/generative DEPS learn routes_surface)

configure_file(version.h.in ${PROJECT_BINARY_DIR}/src/flawforge/version.h @ONLY)

# The SIMD lanes of render/bsdf_lanes.h: without errno, GCC turns its lane
# loop of __builtin_sqrtf into one vsqrtps of the vector's width (nothing in
# these files reads errno after a math call; the roots are IEEE's either way).
# The files split out of integrator.cc and bsdfs.cc keep the flag too, so that
# their code is compiled as it was.
set_source_files_properties(render/integrator.cc render/integrator_path.cc render/integrator_simd.cc
                            render/bsdfs.cc render/material.cc render/bsdf_test.cc
                            PROPERTIES COMPILE_OPTIONS -fno-math-errno)

# One archive of every module but learn, and one of learn. Generators, defect
# models and writers register themselves from static initialisers, so both
# are linked whole.
# (An OBJECT library linked directly puts its objects into the archive.)
add_library(flawforge_lib STATIC)
ff_target_defaults(flawforge_lib)
foreach(m ${FF_MODULES})
  if(NOT m STREQUAL "learn" AND NOT m STREQUAL "routes_generative")
    target_link_libraries(flawforge_lib PUBLIC ff_${m})
  endif()
endforeach()
add_library(flawforge::lib INTERFACE IMPORTED GLOBAL)
target_link_libraries(flawforge::lib INTERFACE "$<LINK_LIBRARY:WHOLE_ARCHIVE,flawforge_lib>")

add_library(flawforge_learn STATIC)
ff_target_defaults(flawforge_learn)
target_link_libraries(flawforge_learn PUBLIC ff_learn ff_routes_generative flawforge::lib)
add_library(flawforge::learn INTERFACE IMPORTED GLOBAL)
target_link_libraries(flawforge::learn INTERFACE "$<LINK_LIBRARY:WHOLE_ARCHIVE,flawforge_learn>"
                                                 flawforge::lib ${TORCH_LIBRARIES})
target_include_directories(flawforge::learn SYSTEM INTERFACE ${TORCH_INCLUDE_DIRS})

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
  if(test_src MATCHES "/learn/|/routes/generative/")
    ff_test(${test_name} SRCS ${test_src} DEPS flawforge::learn)
  else()
    ff_test(${test_name} SRCS ${test_src} DEPS flawforge::lib)
  endif()
  # Only the tests that run the command line wait for it to be linked.
  file(STRINGS ${test_src} runs_cli REGEX "cli_runner\\.h|chromium\\.h|FF_CLI")
  if(TARGET ${test_name} AND runs_cli)
    add_dependencies(${test_name} flawforge)
  endif()
endforeach()

# cad_io_test writes its STEP and IGES parts through Open CASCADE.
if(TARGET cad_io_test)
  target_include_directories(cad_io_test SYSTEM PRIVATE ${FF_OCCT_INCLUDE_DIR})
endif()

# The layers, listed and checked whole (includes against them, include cycles).
if(FF_BUILD_TESTS)
  add_test(NAME layers COMMAND ${PROJECT_SOURCE_DIR}/scripts/layers --quiet)
endif()

# `cmake --install build [--prefix P]`: the command, the headers, both
# archives and flawforgeConfig.cmake (find_package(flawforge); tests/package
# builds a project against it).
include(GNUInstallDirs)
include(CMakePackageConfigHelpers)
install(TARGETS flawforge RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR})
install(FILES $<TARGET_FILE:flawforge_lib> $<TARGET_FILE:flawforge_learn>
        DESTINATION ${CMAKE_INSTALL_LIBDIR})
install(DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/ DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/flawforge
        FILES_MATCHING PATTERN "*.h" PATTERN "*.inc"
        PATTERN "exe" EXCLUDE PATTERN "testing" EXCLUDE PATTERN "*_testing.h" EXCLUDE
        PATTERN "*_test_util.h" EXCLUDE)
install(FILES ${PROJECT_BINARY_DIR}/src/flawforge/version.h
        DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/flawforge)
# What the archive's objects link against, by the imported targets' names
# that the config's find_dependency calls define again.
set(FF_CONFIG_LINK_LIBRARIES ${FF_EXTERNAL} PkgConfig::HTTPLIB ${FF_OCCT_LIBS} MPI::MPI_CXX)
list(JOIN FF_CONFIG_LINK_LIBRARIES ";" FF_CONFIG_LINK_LIBRARIES)
configure_package_config_file(${PROJECT_SOURCE_DIR}/cmake/flawforgeConfig.cmake.in
                              ${PROJECT_BINARY_DIR}/flawforgeConfig.cmake
                              INSTALL_DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/flawforge)
write_basic_package_version_file(${PROJECT_BINARY_DIR}/flawforgeConfigVersion.cmake
                                 COMPATIBILITY SameMinorVersion)
install(FILES ${PROJECT_BINARY_DIR}/flawforgeConfig.cmake
              ${PROJECT_BINARY_DIR}/flawforgeConfigVersion.cmake
        DESTINATION ${CMAKE_INSTALL_LIBDIR}/cmake/flawforge)
