# The layer check of one module, run at build time (cmake -P):
#   -DMODULE=name -DDIR=<module folder> -DALLOWED=<folders it may include, comma-separated>
#   -DSTAMP=<file touched on success>
# Every `#include "flawforge/<folder>/..."` in the module's sources and headers
# (tests excepted: they sit above every layer) must name the module's own
# folder or one of ALLOWED; otherwise the build fails, naming file:line, the
# include and what the module may use. See docs/architecture.md.
cmake_minimum_required(VERSION 3.20)
string(REPLACE "," ";" allowed "${ALLOWED}")
file(GLOB files "${DIR}/*.cc" "${DIR}/*.h")
set(errors "")
foreach(f ${files})
  if(f MATCHES "_test\\.cc$")
    continue()
  endif()
  file(STRINGS "${f}" lines)
  set(n 0)
  foreach(line IN LISTS lines)
    math(EXPR n "${n} + 1")
    if(line MATCHES "^[ \t]*#[ \t]*include[ \t]+\"flawforge/(.+)/[^/]+\"")
      set(folder "${CMAKE_MATCH_1}")
      if(NOT folder IN_LIST allowed)
        file(RELATIVE_PATH rel "${ROOT}" "${f}")
        string(APPEND errors "${rel}:${n}: module ${MODULE} includes flawforge/${folder}/, "
                             "which is not below it in the layers\n")
      endif()
    endif()
  endforeach()
endforeach()
if(errors)
  string(REPLACE "," ", " list "${ALLOWED}")
  message(FATAL_ERROR "layer check failed:\n${errors}"
                      "${MODULE} may include: ${list}\n"
                      "Fix: move the code to the layer it belongs to, or declare the dependency "
                      "in src/flawforge/CMakeLists.txt if it is right (docs/architecture.md).")
endif()
file(TOUCH "${STAMP}")
