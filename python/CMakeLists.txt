# The Python package `flawforge` (docs/python.md): the compiled module
# flawforge._core (pybind11, src/module.cc) beside the package's .py files in
# build/python/flawforge, so that PYTHONPATH=build/python imports it in place;
# `cmake --install` puts the same folder into the interpreter's site-packages.

# Debian's pybind11 and numpy are built for Debian's interpreter; another
# python3 first on PATH (pyenv, a venv without numpy) would not import them.
if(NOT DEFINED Python_EXECUTABLE AND EXISTS /usr/bin/python3)
  set(Python_EXECUTABLE /usr/bin/python3)
endif()
set(PYBIND11_FINDPYTHON ON)
find_package(Python 3 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 2.10 CONFIG REQUIRED)

set(FF_PYTHON_DIR ${CMAKE_BINARY_DIR}/python/flawforge)
pybind11_add_module(flawforge_python MODULE NO_EXTRAS src/module.cc)
set_target_properties(flawforge_python PROPERTIES OUTPUT_NAME _core
                                                  LIBRARY_OUTPUT_DIRECTORY ${FF_PYTHON_DIR})
target_link_libraries(flawforge_python PRIVATE flawforge::learn)
target_compile_options(flawforge_python PRIVATE ${FF_WARNINGS} -Wno-shadow)
if(FF_WERROR)
  target_compile_options(flawforge_python PRIVATE -Werror)
endif()
# Only the module's entry point is exported: this copy of flawforge (and of
# the pybind11 code) stays private to the module, whatever else the process loads.
target_link_options(flawforge_python PRIVATE
                    -Wl,--version-script=${CMAKE_CURRENT_SOURCE_DIR}/src/exports.map)
set_property(TARGET flawforge_python APPEND PROPERTY LINK_DEPENDS
             ${CMAKE_CURRENT_SOURCE_DIR}/src/exports.map)

file(GLOB FF_PY_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/flawforge/*.py)
foreach(py ${FF_PY_SOURCES})
  get_filename_component(name ${py} NAME)
  configure_file(${py} ${FF_PYTHON_DIR}/${name} COPYONLY)
endforeach()

set(FF_PYTHON_INSTALL_DIR
    "lib/python${Python_VERSION_MAJOR}.${Python_VERSION_MINOR}/dist-packages"
    CACHE STRING "Where cmake --install puts the flawforge package, under the prefix")
install(TARGETS flawforge_python LIBRARY DESTINATION ${FF_PYTHON_INSTALL_DIR}/flawforge
        COMPONENT python)
install(FILES ${FF_PY_SOURCES} DESTINATION ${FF_PYTHON_INSTALL_DIR}/flawforge COMPONENT python)

if(FF_BUILD_TESTS)
  file(GLOB FF_PY_TESTS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/tests/test_*.py)
  foreach(t ${FF_PY_TESTS})
    get_filename_component(name ${t} NAME_WE)
    add_test(NAME python_${name}
             COMMAND ${Python_EXECUTABLE} -m pytest -q -p no:cacheprovider ${t})
    set_tests_properties(python_${name} PROPERTIES
      ENVIRONMENT "PYTHONPATH=${CMAKE_BINARY_DIR}/python;PYTHONDONTWRITEBYTECODE=1;FF_SOURCE_DIR=${PROJECT_SOURCE_DIR};FF_CLI=${CMAKE_BINARY_DIR}/bin/flawforge;FF_TEST_TMP=${CMAKE_BINARY_DIR}/test_tmp")
  endforeach()
endif()
