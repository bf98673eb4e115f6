# One helper per target kind.

set(FF_WARNINGS -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor
    -Wold-style-cast -Wcast-align -Wunused -Woverloaded-virtual
    -Wimplicit-fallthrough)

function(ff_target_defaults target)
  target_compile_options(${target} PRIVATE ${FF_WARNINGS} -ffp-contract=off)
  if(FF_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  target_include_directories(${target} PUBLIC ${PROJECT_SOURCE_DIR}/src
                                              ${PROJECT_BINARY_DIR}/src)
endfunction()

# ff_library(NAME SRCS ... DEPS ...)
function(ff_library name)
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_library(${name} STATIC ${ARG_SRCS})
  ff_target_defaults(${name})
  target_link_libraries(${name} PUBLIC ${ARG_DEPS})
endfunction()

# ff_test(NAME SRCS ... DEPS ...): one GoogleTest executable registered with CTest.
function(ff_test name)
  if(NOT FF_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${name} ${ARG_SRCS})
  ff_target_defaults(${name})
  # Test code is compiled at FF_TEST_OPT (after the build type's -O2, so it
  # wins): a fifth less compile time for the suite; the library under test
  # keeps -O2.
  target_compile_options(${name} PRIVATE ${FF_TEST_OPT})
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES
    ENVIRONMENT "FF_SOURCE_DIR=${PROJECT_SOURCE_DIR};FF_CLI=${CMAKE_BINARY_DIR}/bin/flawforge;FF_TEST_TMP=${CMAKE_BINARY_DIR}/test_tmp")
endfunction()

# ff_module(NAME FOLDER [DEPS module...] [EXTERNAL targets...]): one module of
# src/flawforge, an OBJECT library of FOLDER/*.cc (tests excepted) whose files
# may include their own folder and the folders of DEPS and of everything those
# depend on. DEPS must name modules declared before, so the layers are acyclic
# by construction; the include rule is checked on every build
# (cmake/check_layers.cmake). Sets FF_MODULE_<NAME>_FOLDERS (the closure) and
# appends NAME to FF_MODULES.
function(ff_module name folder)
  cmake_parse_arguments(ARG "" "" "DEPS;EXTERNAL" ${ARGN})
  set(folders ${folder})
  foreach(dep ${ARG_DEPS})
    if(NOT DEFINED FF_MODULE_${dep}_FOLDERS)
      message(FATAL_ERROR "module ${name} depends on ${dep}, which is not declared before it "
                          "(declare modules bottom-up; a dependency on a later module would be "
                          "a cycle)")
    endif()
    list(APPEND folders ${FF_MODULE_${dep}_FOLDERS})
  endforeach()
  list(REMOVE_DUPLICATES folders)
  set(FF_MODULE_${name}_FOLDERS ${folders} PARENT_SCOPE)
  set(FF_MODULE_${name}_DEPS ${ARG_DEPS} PARENT_SCOPE)
  set(FF_MODULES ${FF_MODULES} ${name} PARENT_SCOPE)

  file(GLOB srcs CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.cc)
  file(GLOB headers CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${folder}/*.h)
  list(FILTER srcs EXCLUDE REGEX "_test\\.cc$")
  if(FF_EXCLUDE_SRCS)
    list(FILTER srcs EXCLUDE REGEX "${FF_EXCLUDE_SRCS}")
  endif()
  if(NOT srcs)
    message(FATAL_ERROR "module ${name}: no sources in ${folder}/")
  endif()
  add_library(ff_${name} OBJECT ${srcs})
  ff_target_defaults(ff_${name})
  # Position-independent when the Python module (python/, a shared object)
  # is built, so that it links the same archives as the executables. Without
  # semantic interposition GCC still inlines and calls the library's own
  # functions directly, as in an executable: -fpic then costs only a GOT load
  # for another library's data. (The fuzz and sanitizer builds, which leave
  # the module out, keep Debian's -fpie.)
  if(FF_BUILD_PYTHON)
    set_target_properties(ff_${name} PROPERTIES POSITION_INDEPENDENT_CODE ON)
    target_compile_options(ff_${name} PRIVATE -fno-semantic-interposition)
  endif()
  foreach(dep ${ARG_DEPS})
    target_link_libraries(ff_${name} PUBLIC ff_${dep})
  endforeach()
  target_link_libraries(ff_${name} PUBLIC ${ARG_EXTERNAL})

  string(REPLACE ";" "," allowed "${folders}")
  set(stamp ${CMAKE_CURRENT_BINARY_DIR}/layers/${name}.stamp)
  add_custom_command(
    OUTPUT ${stamp}
    COMMAND ${CMAKE_COMMAND} -DMODULE=${name} -DDIR=${CMAKE_CURRENT_SOURCE_DIR}/${folder}
            -DALLOWED=${allowed} -DROOT=${PROJECT_SOURCE_DIR} -DSTAMP=${stamp}
            -P ${PROJECT_SOURCE_DIR}/cmake/check_layers.cmake
    DEPENDS ${srcs} ${headers} ${PROJECT_SOURCE_DIR}/cmake/check_layers.cmake
    COMMENT "Checking the layers of ${name}"
    VERBATIM)
  add_custom_target(ff_${name}_layers DEPENDS ${stamp})
  add_dependencies(ff_${name} ff_${name}_layers)
endfunction()
