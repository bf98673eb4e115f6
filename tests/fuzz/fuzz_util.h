// What every fuzz target of tests/fuzz shares: the oracle and scratch files.
//
// The oracle is flawforge's promise about bad input: it is a flawforge::Error
// (what, where, fix; the CLI prints it and exits 2), never a crash, a hang,
// another exception (the CLI's "internal error", exit 1) or a failed
// FF_CHECK. So a target runs the parser under Parse(), which lets
// flawforge::Error through and aborts on anything else; ASan and UBSan
// (FF_FUZZ=ON builds) abort on memory and undefined-behaviour errors.
#pragma once

#include <unistd.h>

#include <cstddef>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <exception>
#include <filesystem>
#include <fstream>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <string>
#include <string_view>
#include <typeinfo>
#include <vector>

#include "flawforge/util/error.h"

// Called once before the first input (libFuzzer, and the replay main; this
// header is included by the one source of each target):
// images are capped at 2^18 pixels (OpenCV's limit, which flawforge's strict
// JPEG decoder shares), so that a header claiming a huge image is decoded as
// the error it is for flawforge rather than spending the run's memory.
extern "C" int LLVMFuzzerInitialize(int* /*argc*/, char*** /*argv*/) {
  ::setenv("OPENCV_IO_MAX_IMAGE_PIXELS", "262144", /*overwrite=*/0);
  return 0;
}

namespace flawforge::fuzz {

namespace fs = std::filesystem;

// Runs `parse`; a flawforge::Error is the expected answer to bad input.
template <typename F>
void Parse(F&& parse) {
  try {
    parse();
  } catch (const Error& e) {
    // Bad input, reported as it should be (FF_FUZZ_VERBOSE=1 prints it,
    // to see how deep a seed gets).
    if (std::getenv("FF_FUZZ_VERBOSE") != nullptr) std::fprintf(stderr, "%s\n", e.Format().c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "fuzz: not a flawforge::Error (%s): %s\n", typeid(e).name(), e.what());
    std::abort();
  } catch (...) {
    std::fprintf(stderr, "fuzz: a non-std exception escaped\n");
    std::abort();
  }
}

// A scratch folder of this process (in /dev/shm when there is one, so that
// path-based parsers cost no disk I/O), emptied on each call.
inline fs::path FreshDir() {
  static const fs::path root = [] {
    const fs::path shm = "/dev/shm";
    std::error_code ec;
    const fs::path base = fs::is_directory(shm, ec) ? shm : fs::temp_directory_path();
    return base / ("flawforge_fuzz_" + std::to_string(::getpid()));
  }();
  std::error_code ec;
  fs::remove_all(root, ec);
  fs::create_directories(root);
  return root;
}

inline void WriteBytes(const fs::path& path, std::string_view bytes);

// Files that recipes, scenes and material files of the seed corpora name,
// written into `dir`: 8 x 8 texture maps albedo.png, roughness.png,
// metallic.png, normal.png; photos/good_0.png and good_1.png (64 x 64 grey);
// brdf.csv (a measured BRDF of 24 samples); real/Crack/r0.png with its
// r0_mask.png (a real defect, 32 x 32).
inline void WriteStockFiles(const fs::path& dir) {
  cv::Mat albedo(8, 8, CV_8UC3, cv::Scalar(120, 130, 140));
  cv::imwrite((dir / "albedo.png").string(), albedo);
  cv::imwrite((dir / "roughness.png").string(), cv::Mat(8, 8, CV_8UC1, cv::Scalar(90)));
  cv::imwrite((dir / "metallic.png").string(), cv::Mat(8, 8, CV_8UC1, cv::Scalar(255)));
  cv::imwrite((dir / "normal.png").string(), cv::Mat(8, 8, CV_8UC3, cv::Scalar(255, 128, 128)));
  fs::create_directories(dir / "photos");
  for (int i = 0; i < 2; ++i) {
    cv::Mat photo(64, 64, CV_8UC1);
    for (int y = 0; y < photo.rows; ++y) {
      for (int x = 0; x < photo.cols; ++x)
        photo.at<uint8_t>(y, x) = static_cast<uint8_t>(100 + (x * 7 + y * 3 + i) % 40);
    }
    cv::imwrite((dir / "photos" / ("good_" + std::to_string(i) + ".png")).string(), photo);
  }
  std::string csv = "theta_i,phi_i,theta_o,phi_o,r,g,b\n";
  for (int i = 0; i < 24; ++i) {
    csv += std::to_string(3 * i) + ",0," + std::to_string(80 - 3 * i) + ",180,0.5,0.4,0.3\n";
  }
  WriteBytes(dir / "brdf.csv", csv);
  fs::create_directories(dir / "real" / "Crack");
  cv::Mat defect(32, 32, CV_8UC1, cv::Scalar(110));
  cv::Mat mask(32, 32, CV_8UC1, cv::Scalar(0));
  cv::line(defect, {4, 16}, {28, 18}, cv::Scalar(40), 2);
  cv::line(mask, {4, 16}, {28, 18}, cv::Scalar(255), 2);
  cv::imwrite((dir / "real" / "Crack" / "r0.png").string(), defect);
  cv::imwrite((dir / "real" / "Crack" / "r0_mask.png").string(), mask);
}

inline void WriteBytes(const fs::path& path, std::string_view bytes) {
  fs::create_directories(path.parent_path());
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  out.write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
  if (!out) {
    std::fprintf(stderr, "fuzz: could not write %s\n", path.c_str());
    std::abort();
  }
}

// Splits an input into parts at a separator line "\n--\n" (the seed corpora
// use it to hold several files in one input, e.g. a rig file and its lights).
inline std::vector<std::string_view> SplitParts(std::string_view data, size_t max_parts) {
  std::vector<std::string_view> parts;
  constexpr std::string_view kSep = "\n--\n";
  while (parts.size() + 1 < max_parts) {
    const size_t at = data.find(kSep);
    if (at == std::string_view::npos) break;
    parts.push_back(data.substr(0, at));
    data.remove_prefix(at + kSep.size());
  }
  parts.push_back(data);
  while (parts.size() < max_parts) parts.emplace_back();
  return parts;
}

inline std::string_view AsText(const uint8_t* data, size_t size) {
  return {reinterpret_cast<const char*>(data), size};
}

}  // namespace flawforge::fuzz
