// A structural check of MATLAB v5 / v7 files before matio reads them.
//
// matio trusts the sizes a file declares: a name, a dimension or a cell count
// becomes a malloc of that many bytes before a byte of it is read, so a
// 200-byte damaged file can make it allocate (and touch) gigabytes
// (tests/fuzz/normals found 2.8 GB). CheckMatFile walks the file's data
// elements, inflating compressed ones, and refuses any size that the bytes
// after it cannot back, so that what matio then allocates is bounded by the
// file itself.
#pragma once

#include <string>

namespace flawforge::ps {

// The container a MATLAB file uses.
enum class MatFormat {
  kV5,    // v5 / v6 / v7: MATLAB data elements, zlib-compressed or not (checked)
  kHdf5,  // v7.3: an HDF5 file behind a 512-byte header (HDF5 checks its own)
};

// Checks `path` as described above. Throws flawforge::Error naming the file
// for anything that is not a MATLAB v5-v7.3 file (v4 files cannot hold an
// H x W x 3 array), and for a v5 file with an element cut short, a size the
// file cannot hold, a compressed element that does not inflate, or nesting
// deeper than 32 levels.
MatFormat CheckMatFile(const std::string& path);

}  // namespace flawforge::ps
