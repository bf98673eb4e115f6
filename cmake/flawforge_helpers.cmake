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
  target_link_libraries(${name} PRIVATE ${ARG_DEPS} GTest::gtest GTest::gtest_main)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/tests)
  add_test(NAME ${name} COMMAND ${name})
  set_tests_properties(${name} PROPERTIES
    ENVIRONMENT "FF_SOURCE_DIR=${PROJECT_SOURCE_DIR};FF_CLI=${CMAKE_BINARY_DIR}/bin/flawforge;FF_TEST_TMP=${CMAKE_BINARY_DIR}/test_tmp")
endfunction()
