# One fuzz target per parser of user input: NAME_fuzz.cc, with its seed
# corpus in corpus/NAME/ (and crashers/NAME/, see below) (fuzz_util.h holds the oracle). FF_FUZZ=ON links
# each with libFuzzer (scripts/fuzz runs them); the plain build links the
# replay main and CTest replays the corpus (fuzz_replay_NAME).
file(GLOB FF_FUZZ_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*_fuzz.cc)
add_custom_target(fuzz)
foreach(src ${FF_FUZZ_SRCS})
  get_filename_component(stem ${src} NAME_WE)
  string(REGEX REPLACE "_fuzz$" "" name ${stem})
  set(target fuzz_${name})
  add_executable(${target} ${src})
  ff_target_defaults(${target})
  target_include_directories(${target} PRIVATE ${PROJECT_SOURCE_DIR})
  target_link_libraries(${target} PRIVATE flawforge::lib)
  # The judge's dataset reader is learn/data.cc, which includes no torch:
  # compiled in, so that this target does not link libtorch.
  if(name STREQUAL "judge_dataset")
    target_sources(${target} PRIVATE ${PROJECT_SOURCE_DIR}/src/flawforge/learn/data.cc)
  endif()
  set_target_properties(${target} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
  if(FF_FUZZ)
    target_link_options(${target} PRIVATE -fsanitize=fuzzer)
  else()
    target_sources(${target} PRIVATE replay_main.cc)
    target_compile_options(${target} PRIVATE ${FF_TEST_OPT})
    add_test(NAME fuzz_replay_${name}
             COMMAND ${target} ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${name})
    # crashers/NAME/: fixed findings that must run in a process of their own
    # (an Assimp assertion leaves Assimp's heap unsafe for a later import in
    # the same process), one test each, kept out of libFuzzer's seed corpus.
    file(GLOB crashers ${CMAKE_CURRENT_SOURCE_DIR}/crashers/${name}/*)
    foreach(crasher ${crashers})
      get_filename_component(crasher_name ${crasher} NAME)
      add_test(NAME fuzz_crasher_${name}_${crasher_name} COMMAND ${target} ${crasher})
    endforeach()
  endif()
  add_dependencies(fuzz ${target})
endforeach()
