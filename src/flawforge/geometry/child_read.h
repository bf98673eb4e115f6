// Third-party readers run in a child process: Open CASCADE's STEP reader
// and Assimp's importers crash on some malformed files (segfaults, heap
// corruption: tests/fuzz found both), and a crash must be an error naming
// the file, not the end of a generation. The child (fork) reads, sends back
// the mesh or its flawforge::Error and its log lines, and exits; the
// reader's process-wide state cannot carry from one file into the next.
#pragma once

#include <functional>
#include <string>

#include "flawforge/geometry/mesh.h"

namespace flawforge::geometry {

// Runs `read` in a child process and returns its mesh (positions, normals,
// UVs, triangles, regions). A flawforge::Error thrown there is rethrown here;
// another exception, a crash (a signal) or a child that stops answering is a
// flawforge::Error naming `path` and `reader` ("Open CASCADE's reader"),
// with `fix` as its fix. The child's log lines are logged here.
//
// `cache_key` non-empty: the mesh is kept (for the process's lifetime, a few
// files at a time) under that key, and a later call with the same key
// returns it without reading; the key must name everything the mesh depends
// on (the file's path, size and time, the reading options).
TriangleMesh ReadInChildProcess(const std::string& path, const std::string& reader,
                                const std::string& fix, const std::string& cache_key,
                                const std::function<TriangleMesh()>& read);

// A cache key for `path`: its absolute path, size and modification time.
std::string FileIdentity(const std::string& path);

}  // namespace flawforge::geometry
