// Height from a normal map: Frankot-Chellappa (Fourier) and a DCT Poisson
// solver, both through flawforge's own DCTs (ps/fft.h) where the sides factor
// into 2, 3 and 5, else through OpenCV's transforms.
//
// Conventions: normals as in ps/solver.h (x right, y up, z toward the camera,
// channels (x, y, z)). The height z grows toward the camera. Row r of the image
// is at y = -r * pixel_size, column c at x = c * pixel_size.
//
// Mask: both integrators take the surface gradient as 0 outside the mask (and
// where a normal is missing or grazing), i.e. they integrate the object as if
// it continued flat outside its silhouette. Inside a mask that touches no step
// this is exact; at a silhouette with a height step the step is spread over the
// region near the border. Heights are shifted so that their mean inside the
// mask is 0, and are 0 outside it.
#pragma once

#include <opencv2/core.hpp>
#include <string>

namespace flawforge::ps {

// How normals are integrated.
struct IntegrateOptions {
  // "poisson" (DCT, Neumann boundary) or "frankot_chellappa" (Fourier, mirrored).
  std::string method = "poisson";
  // Size of a pixel on the part in micrometres; heights come out in micrometres. 0: in pixels.
  double pixel_size_um = 0.0;
  // Normals with z below this are treated as missing (their slope would be unbounded).
  double min_normal_z = 0.05;

  // Throws flawforge::Error naming the first invalid field.
  void Check() const;
};

// Surface gradients (dz/dx, dz/dy along image columns and rows, rows DOWN) in
// height units per pixel, from a normal map; 0 outside `mask` (CV_8UC1, empty =
// all) and where n_z < min_normal_z. Returns CV_32FC2 (d/dcol, d/drow).
cv::Mat GradientsFromNormals(const cv::Mat& normal, const cv::Mat& mask,
                             const IntegrateOptions& options);

// Integrates CV_32FC2 gradients (d/dcol, d/drow; height units per pixel) by the
// least-squares solution of the grid's finite-difference equations
// z[c+1] - z[c] = (g[c] + g[c+1]) / 2, whose normal equations are a Poisson
// equation with Neumann boundary that the DCT-II diagonalises. Mean height 0.
cv::Mat IntegratePoisson(const cv::Mat& gradients);

// Integrates CV_32FC2 gradients by Frankot-Chellappa: the projection of the
// gradient field onto integrable fields in the Fourier domain, after mirroring
// the field to twice its size so that it is periodic without a seam. Mean 0.
cv::Mat IntegrateFrankotChellappa(const cv::Mat& gradients);

// Height map (CV_32FC1) from a normal map with the chosen method; micrometres
// if options.pixel_size_um > 0, else pixels. Mean 0 inside the mask, 0 outside.
cv::Mat HeightFromNormals(const cv::Mat& normal, const cv::Mat& mask,
                          const IntegrateOptions& options);

}  // namespace flawforge::ps
