// Comparing renders with photos: loading a photo as linear float, the
// exposure gain that best maps a render onto it, a small 2-D alignment, and
// the losses the fitters minimise (1 - SSIM, L1, L2, 1 - MS-SSIM), each over
// an optional mask. Shared by fit-material, texture fitting and compare-optics.
//
// Conventions: images are CV_32FC1 or CV_32FC3 (BGR, as OpenCV), linear,
// nominally in [0, 1]; masks are CV_8UC1, non-zero = compared. A render (RGB)
// compared with a grey photo is first reduced to its Rec. 709 luminance
// (MatchChannels).
#pragma once

#include <opencv2/core.hpp>
#include <string>
#include <vector>

namespace flawforge {
class ThreadPool;
}

namespace flawforge::fit {

// Reads a photo as linear float with 1 or 3 channels (alpha dropped): 8-bit
// files are decoded from sRGB, 16-bit files and float files (EXR, TIFF) are
// taken as linear. Throws flawforge::Error naming the path if it is missing
// or unreadable.
cv::Mat LoadPhoto(const std::string& path);

// `image` with `channels` channels: unchanged if it has them already; 3 → 1
// by Rec. 709 luminance (0.2126 R + 0.7152 G + 0.0722 B, linear); 1 → 3 by
// copying. CV_32F in and out.
cv::Mat MatchChannels(const cv::Mat& image, int channels);

// What the fitters minimise.
enum class Loss {
  kSsim,    // 1 - SSIM (metrics/ssim.h, data range 1)
  kL1,      // mean |render - photo|
  kL2,      // mean (render - photo)²
  kMsSsim,  // 1 - MS-SSIM (needs both sides >= 176 px)
};

// "ssim", "l1", "l2", "ms_ssim" → Loss; throws flawforge::Error listing them otherwise.
Loss ParseLoss(const std::string& name);
// The recipe name of `loss`.
const char* LossName(Loss loss);

// Loss between `render` and `photo` (same size, type and channel count) over
// the pixels where `mask` is non-zero (empty: all pixels). L1 and L2 average
// over the masked pixels and channels. The SSIM losses set both images to 0
// outside the mask (windows there then agree exactly) and scale 1 - SSIM by
// the image's area over the mask's, so that the figure does not shrink with
// the mask. Throws flawforge::Error for mismatched images, an empty mask, or
// an image too small for the loss. `pool` null runs on the calling thread.
double ImageLoss(Loss loss, const cv::Mat& render, const cv::Mat& photo, const cv::Mat& mask = {},
                 ThreadPool* pool = nullptr);

// The gain g ≥ 0 minimising Σ (g · render - photo)² over the mask (all
// channels): g = <render, photo> / <render, render>; 1 if the render is black
// there.
double ExposureGain(const cv::Mat& render, const cv::Mat& photo, const cv::Mat& mask = {});

// A translation of a photo relative to a reference.
struct Alignment {
  // How far the photo's content lies right (x) and down (y) of the
  // reference's, pixels.
  cv::Point2d shift_px{0.0, 0.0};
  // Phase-correlation peak (0 to 1; near 0: no reliable match).
  double response = 0.0;
};

// Estimates the translation of `photo` against `reference` by phase
// correlation (sub-pixel, on grey images with a Hann window). Throws
// flawforge::Error (naming `what`) if it exceeds `max_shift_px` in either axis.
Alignment EstimateShift(const cv::Mat& reference, const cv::Mat& photo, double max_shift_px,
                        const std::string& what = "photo");

// Moves `photo` by -alignment.shift_px (so it lines up with the reference),
// bilinearly. If `valid` is given it receives a CV_8UC1 mask of the pixels
// that came from inside the photo (255) rather than from beyond its border (0).
cv::Mat ApplyAlignment(const cv::Mat& photo, const Alignment& alignment, cv::Mat* valid = nullptr);

// Photo | render | render ... side by side (each converted to 3 channels,
// sRGB-encoded, 8-bit), for before/after figures.
cv::Mat SideBySide(const std::vector<cv::Mat>& images);

}  // namespace flawforge::fit
