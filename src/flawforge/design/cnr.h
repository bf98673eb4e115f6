// The contrast-to-noise ratio (CNR) of a defect in an image or map: how far
// the defect's pixels stand out of the intact surface around it, in units of
// that surface's own noise.
//
// For a defect mask D and a ring R of intact surface around it (pixels whose
// distance to D lies in (gap, gap + width], on the part, outside every defect
// and where the map is valid), each channel c of the map is detrended by the
// least-squares plane a + b x + c y fitted over R (so the smooth shading of a
// curved part or of a light's falloff is not counted as contrast or noise),
// and with r_c the residual
//
//   σ² = Σ_c Σ_R r_c² / (|R| − 3)     (noise: the ring's residual variance)
//   S² = Σ_c mean_D r_c²               (the defect's mean square deviation)
//   CNR = sqrt(max(0, S² − σ²)) / σ
//
// S² − σ² estimates the defect's signal power with the noise it shares with
// the ring taken out, so a region of pure noise scores about 0 and a noise-free
// map of a real defect a large number; CNR is the RMS signal over the RMS
// noise. A mean difference |mean_D − mean_R| / σ_R is not used: a symmetric
// dent under one light is bright on one side and dark on the other, and its
// normals tilt every way, so its mean is that of the intact surface.
#pragma once

#include <opencv2/core.hpp>
#include <vector>

namespace flawforge::design {

// Where the ring lies.
struct CnrOptions {
  // Gap between the defect mask and its ring, pixels.
  int gap_px = 1;
  // Width of the ring, in units of the defect's equivalent radius
  // sqrt(area / π), clamped to [min_ring_px, max_ring_px].
  double ring_width_radii = 0.75;
  int min_ring_px = 3;
  int max_ring_px = 20;
  // Fewest ring pixels, and fewest defect pixels, for a score.
  int min_ring_pixels = 20;
  int min_defect_pixels = 3;
  // Floor of σ² per channel: a ring that quantisation left flat still has
  // that much noise (the sensor's LSB² / 12 for raw captures; 0: none).
  double min_noise_variance = 0.0;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// The ring of intact surface around `defect` (CV_8UC1, nonzero in the
// defect): pixels of `allowed` (CV_8UC1, nonzero where intact surface may
// count) in the band the options give. CV_8UC1 0/255.
cv::Mat IntactRing(const cv::Mat& defect, const cv::Mat& allowed, const CnrOptions& options);

// The CNR of the defect `defect` against `ring` in a map of one or more
// CV_32FC1 channels (all of one size), as defined above; a negative value
// when there are too few defect or ring pixels to tell. A noise-free ring
// (σ = 0) gives 1e6 for any defect with signal.
double DefectCnr(const std::vector<cv::Mat>& channels, const cv::Mat& defect, const cv::Mat& ring,
                 const CnrOptions& options);

}  // namespace flawforge::design
