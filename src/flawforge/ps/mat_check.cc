#include "flawforge/ps/mat_check.h"

#include <zlib.h>

#include <algorithm>
#include <cstdint>
#include <cstring>
#include <string>
#include <string_view>

#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::ps {
namespace {

// MAT v5 data types and array classes (MATLAB's "MAT-File Format").
constexpr uint32_t kMiInt8 = 1, kMiInt32 = 5, kMiUint32 = 6, kMiMatrix = 14, kMiCompressed = 15;
constexpr uint32_t kClassCell = 1, kClassStruct = 2, kClassObject = 3, kClassSparse = 5;
constexpr int kMaxDepth = 32;
constexpr size_t kHeaderBytes = 128;

class MatWalker {
 public:
  MatWalker(const std::string& path, bool swap) : path_(path), swap_(swap) {}

  // Checks the top-level elements of `file` after its header.
  void TopLevel(std::string_view file) {
    size_t at = kHeaderBytes;
    while (at < file.size()) {
      const std::string_view rest = file.substr(at);
      if (rest.size() < 8) {
        // MATLAB pads an uncompressed file's end to 8 bytes with zeros.
        if (rest.find_first_not_of('\0') == std::string_view::npos) return;
        Damaged("it ends in the middle of a data element's tag");
      }
      const uint32_t type = U32(rest.data());
      const uint32_t bytes = U32(rest.data() + 4);
      if ((type >> 16) != 0) {  // a small element (type and size in one word)
        at += 8;
        continue;
      }
      if (bytes > rest.size() - 8) {
        Damaged("a data element of " + std::to_string(bytes) + " bytes has only " +
                std::to_string(rest.size() - 8) + " bytes left in the file");
      }
      const std::string_view body = rest.substr(8, bytes);
      if (type == kMiCompressed) {
        const std::string inflated = Inflate(body);
        const std::string_view element(inflated);
        if (U32(element.data()) == kMiMatrix) Matrix(element.substr(8), 0);
        at += 8 + static_cast<size_t>(bytes);  // compressed elements are not padded
      } else {
        if (type == kMiMatrix) Matrix(body, 0);
        at += 8 + Padded(bytes);
      }
    }
  }

 private:
  struct Sub {
    uint32_t type = 0;
    std::string_view data;
  };

  [[noreturn]] void Damaged(const std::string& why) const {
    throw Error("the MATLAB file is damaged or cut short: " + why, path_,
                "replace it with a complete copy (save it again from MATLAB with "
                "save(..., '-v7'))");
  }

  uint32_t U32(const char* p) const {
    uint32_t v = 0;
    std::memcpy(&v, p, 4);
    return swap_ ? __builtin_bswap32(v) : v;
  }

  static size_t Padded(uint32_t bytes) { return (static_cast<size_t>(bytes) + 7) / 8 * 8; }

  // Reads one sub-element of a matrix at the front of `*rest` and advances.
  Sub Next(std::string_view* rest, const char* what) const {
    if (rest->size() < 8) Damaged("an array's " + std::string(what) + " is missing");
    const uint32_t word = U32(rest->data());
    Sub sub;
    if ((word >> 16) != 0) {  // small data element: size in the upper half
      sub.type = word & 0xffffu;
      const uint32_t bytes = word >> 16;
      if (bytes > 4) Damaged("an array's " + std::string(what) + " has a bad small-element size");
      sub.data = rest->substr(4, bytes);
      rest->remove_prefix(8);
      return sub;
    }
    sub.type = word;
    const uint32_t bytes = U32(rest->data() + 4);
    if (bytes > rest->size() - 8) {
      Damaged("an array's " + std::string(what) + " claims " + std::to_string(bytes) +
              " bytes, more than its array holds");
    }
    sub.data = rest->substr(8, bytes);
    rest->remove_prefix(std::min(rest->size(), 8 + Padded(bytes)));
    return sub;
  }

  // Checks the body of an miMATRIX element (everything after its tag).
  void Matrix(std::string_view rest, int depth) {
    if (rest.empty()) return;  // an empty array (e.g. an empty cell)
    if (depth > kMaxDepth) Damaged("its arrays nest deeper than 32 levels");
    const Sub flags = Next(&rest, "flags");
    if (flags.type != kMiUint32 || flags.data.size() != 8)
      Damaged("an array's flags are malformed");
    const uint32_t cls = U32(flags.data.data()) & 0xffu;
    const uint32_t nzmax = U32(flags.data.data() + 4);
    const Sub dims = Next(&rest, "dimensions");
    if (dims.type != kMiInt32 || dims.data.size() < 8 || dims.data.size() % 4 != 0) {
      Damaged("an array's dimensions are malformed");
    }
    // Every element of an array needs at least one byte of the file (data
    // stored as a narrower type than its class still takes one): a product
    // above what is left is a lie, and the check stops before it overflows.
    uint64_t count = 1;
    uint64_t last_dim = 0;
    for (size_t i = 0; i < dims.data.size(); i += 4) {
      const auto d = static_cast<int32_t>(U32(dims.data.data() + i));
      if (d < 0) Damaged("an array has a negative dimension");
      last_dim = static_cast<uint64_t>(d);
      count = count == 0 ? 0 : std::min<uint64_t>(count * last_dim, uint64_t{1} << 40);
    }
    Next(&rest, "name");
    const uint64_t left = rest.size();
    const auto too_big = [&](uint64_t need, const std::string& what) {
      if (need > left) {
        Damaged("an array claims " + what + " in " + std::to_string(left) + " bytes");
      }
    };
    switch (cls) {
      case kClassCell: {
        too_big(count * 8, std::to_string(count) + " cells");
        for (uint64_t i = 0; i < count; ++i) Child(&rest, depth);
        break;
      }
      case kClassStruct:
      case kClassObject: {
        if (cls == kClassObject) Next(&rest, "class name");
        const Sub length = Next(&rest, "field-name length");
        if (length.data.size() != 4) Damaged("a struct's field-name length is malformed");
        const uint32_t name_bytes = U32(length.data.data());
        const Sub names = Next(&rest, "field names");
        if (names.type != kMiInt8 || (name_bytes == 0 && !names.data.empty()) ||
            (name_bytes != 0 && names.data.size() % name_bytes != 0)) {
          Damaged("a struct's field names are malformed");
        }
        const uint64_t fields = name_bytes == 0 ? 0 : names.data.size() / name_bytes;
        const uint64_t children = std::min<uint64_t>(count * fields, uint64_t{1} << 40);
        too_big(children * 8, std::to_string(children) + " struct fields");
        for (uint64_t i = 0; i < children; ++i) Child(&rest, depth);
        break;
      }
      case kClassSparse:
        too_big(nzmax, std::to_string(nzmax) + " non-zero entries");
        too_big(last_dim + 1, std::to_string(last_dim) + " columns");
        break;
      default:  // numeric, logical, char and the classes matio does not read
        too_big(count, std::to_string(count) + " elements");
        break;
    }
  }

  // Checks the miMATRIX element at the front of `*rest` (a cell or a field).
  void Child(std::string_view* rest, int depth) {
    const Sub sub = Next(rest, "cell or field");
    if (sub.type != kMiMatrix) Damaged("a cell or field is not an array");
    Matrix(sub.data, depth + 1);
  }

  // Inflates a compressed element: its first 8 bytes are the tag of the
  // element inside, and the rest must inflate to exactly the size that tag
  // declares. The output grows with what really inflates, never with what
  // the tag claims.
  std::string Inflate(std::string_view in) const {
    z_stream z{};
    if (inflateInit(&z) != Z_OK) Damaged("zlib could not start");
    z.next_in = reinterpret_cast<Bytef*>(const_cast<char*>(in.data()));
    z.avail_in = static_cast<uInt>(in.size());
    std::string out;
    uint64_t want = 8;  // the tag first, then what it declares
    char chunk[1 << 15];
    int rc = Z_OK;
    while (out.size() < want && rc == Z_OK) {
      const auto room = static_cast<uInt>(std::min<uint64_t>(sizeof chunk, want - out.size()));
      z.next_out = reinterpret_cast<Bytef*>(chunk);
      z.avail_out = room;
      rc = inflate(&z, Z_NO_FLUSH);
      out.append(chunk, room - z.avail_out);
      if (want == 8 && out.size() >= 8) {
        const uint32_t type = U32(out.data());
        want = (type >> 16) != 0 ? 8 : 8 + uint64_t{U32(out.data() + 4)};
      }
      if (rc == Z_BUF_ERROR && z.avail_in == 0) break;
      if (rc == Z_BUF_ERROR) rc = Z_OK;
    }
    inflateEnd(&z);
    if (rc != Z_OK && rc != Z_STREAM_END) {
      Damaged("a compressed variable does not inflate (zlib: " +
              std::string(z.msg != nullptr ? z.msg : "error " + std::to_string(rc)) + ")");
    }
    if (out.size() < want) {
      Damaged("a compressed variable inflates to " + std::to_string(out.size()) +
              " bytes, short of the " + std::to_string(want) + " it declares");
    }
    return out;
  }

  std::string path_;
  bool swap_;
};

}  // namespace

MatFormat CheckMatFile(const std::string& path) {
  const std::string file = ReadFile(path);
  const auto not_mat = [&](const std::string& why) {
    return Error("not a MATLAB v5-v7.3 file (" + why + ")", path,
                 "save it from MATLAB with save(..., '-v7'), or give a PNG/EXR/PFM normal map");
  };
  if (file.size() < kHeaderBytes) throw not_mat("shorter than a MAT-file header");
  // The header ends in a version (0x0100 for v5-v7, 0x0200 for v7.3) and
  // "IM" as the writer's machine stored it: "MI" means the other byte order.
  const char* tail = file.data() + 124;
  bool swap = false;
  if (tail[2] == 'M' && tail[3] == 'I') {
    swap = true;
  } else if (!(tail[2] == 'I' && tail[3] == 'M')) {
    throw not_mat("no MAT-file endian mark; a v4 file cannot hold an H x W x 3 array");
  }
  uint16_t version = 0;
  std::memcpy(&version, tail, 2);
  if (swap) version = __builtin_bswap16(version);
  if (version == 0x0200) return MatFormat::kHdf5;
  if (version != 0x0100) throw not_mat("unknown MAT-file version " + std::to_string(version));
  MatWalker(path, swap).TopLevel(file);
  return MatFormat::kV5;
}

}  // namespace flawforge::ps
