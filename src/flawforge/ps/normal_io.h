// Normal-map files and angular-error metrics.
//
// In memory a normal map is CV_32FC3 with channels (x, y, z) in the camera
// frame of ps/solver.h; (0, 0, 0) means "no normal". In files the channels are
// RGB = (x, y, z): OpenCV stores BGR, so the writers and readers here reverse
// the channel order.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace flawforge::ps {

// Writes `normal` as a 16-bit RGB PNG with RGB = (n + 1) / 2 (a missing normal
// becomes mid-grey, which reads back as missing). Atomic (temp + rename).
void WriteNormalPng(const std::string& path, const cv::Mat& normal);

// Writes `normal` as a float EXR with R, G, B = x, y, z. Atomic.
void WriteNormalExr(const std::string& path, const cv::Mat& normal);

// Reads a normal map, by extension:
//  - .png (8 or 16-bit RGB): n = 2 v - 1, renormalised;
//  - .exr, .pfm (float RGB): taken as (x, y, z) unchanged;
//  - .mat (MATLAB v5, compressed or not, or v7.3): the variable `Normal_gt` (as
//    DiLiGenT), else the only H x W x 3 numeric array in the file.
// Pixels whose normal is far from unit length (< 0.5 or > 1.5, e.g. zeros
// outside the object) become (0, 0, 0). Throws flawforge::Error naming the path
// on a missing, unreadable or malformed file.
cv::Mat ReadNormals(const std::string& path);

// Reads a MATLAB file's H x W x 3 normal array (see ReadNormals).
cv::Mat ReadNormalsMat(const std::string& path);

// Mean and median angular error between two normal maps.
struct AngularErrorStats {
  // Mean angle between the normals, degrees.
  double mean_deg = 0.0;
  // Median angle, degrees.
  double median_deg = 0.0;
  // Pixels compared: in the mask, with a normal in both maps.
  int64_t pixels = 0;
};

// Per-pixel angle (degrees, CV_32FC1) between `estimate` and `truth`; -1 where
// either has no normal or `mask` (CV_8UC1, empty = all) is 0.
cv::Mat AngularErrorMap(const cv::Mat& estimate, const cv::Mat& truth, const cv::Mat& mask);

// Mean and median of AngularErrorMap over the compared pixels. Throws
// flawforge::Error if the maps differ in size or no pixel can be compared.
AngularErrorStats AngularError(const cv::Mat& estimate, const cv::Mat& truth, const cv::Mat& mask);

}  // namespace flawforge::ps
