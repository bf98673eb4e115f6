// Full-reference image similarity: SSIM (Wang et al. 2004), MS-SSIM (Wang,
// Simoncelli & Bovik 2003) and PSNR.
//
// SSIM matches scikit-image's
//   structural_similarity(a, b, gaussian_weights=True, sigma=1.5,
//                         use_sample_covariance=False, data_range=R, channel_axis=-1)
// to about 1e-6: an 11 x 11 Gaussian window (sigma 1.5, radius int(3.5 sigma + 0.5)
// = 5), K1 = 0.01, K2 = 0.03, and the mean of the SSIM map over the interior
// that skimage keeps (5 pixels cropped on each side; inside it the window never
// leaves the image, so no border rule enters the figure). Colour images are the
// mean of the per-channel values.
//
// The five local moments (mean x, mean y, var x, var y, cov xy) are filtered
// separably in float in one fused pass per output row, rows in parallel; the
// pixels are first scaled to [0, 1] by the data range and centred, which keeps
// E[x^2] - E[x]^2 accurate in float; sums are in double, in a fixed order, so
// the value does not depend on the thread count.
#pragma once

#include <opencv2/core.hpp>

namespace flawforge {
class ThreadPool;
}

namespace flawforge::metrics {

// Smallest side SSIM accepts (the window, as skimage).
inline constexpr int kSsimWindow = 11;

// Mean SSIM of two images of equal size and channel count (1 to 4 channels;
// 8U, 16U, 32F or 64F; compared as stored). `data_range` is the span of
// possible values (1 for float images in [0, 1], 255 for 8-bit). `pool` null
// runs on the calling thread. Throws flawforge::Error for mismatched or too
// small images or a data range <= 0.
double Ssim(const cv::Mat& a, const cv::Mat& b, double data_range, ThreadPool* pool = nullptr);

// Mean SSIM and mean contrast-structure term (the SSIM map without the
// luminance factor) of one channel pair, both CV_32FC1; the building block of
// Ssim and MsSsim.
struct SsimTerms {
  double ssim = 0.0, cs = 0.0;
};
SsimTerms SsimChannel(const cv::Mat& a, const cv::Mat& b, double data_range, ThreadPool* pool);

// MS-SSIM over 5 scales with the weights of Wang et al. 2003 (0.0448, 0.2856,
// 0.3001, 0.2363, 0.1333): the product of the mean contrast-structure term at
// scales 1-4 and the mean SSIM at scale 5, each to its weight, halving the
// image by 2 x 2 averaging between scales (odd last rows / columns dropped).
// Negative terms are clamped to 0 (as pytorch-msssim) so that the weighted
// product stays real. Needs both sides >= 11 * 16 = 176 pixels. Colour: mean
// over channels.
double MsSsim(const cv::Mat& a, const cv::Mat& b, double data_range, ThreadPool* pool = nullptr);

// Mean of the SSIM map of one channel pair over the pixels where `mask`
// (CV_8UC1, same size) is non-zero: for comparing two objects on a flat
// backdrop (a defect cut out of its photo), where the backdrop's own SSIM of 1
// would otherwise dominate. Same window and constants as Ssim; the local
// moments are taken with the image mirrored past its border, so every masked
// pixel counts. Throws for a mask of another size or with no pixel set.
double MaskedSsim(const cv::Mat& a, const cv::Mat& b, const cv::Mat& mask, double data_range);

// PSNR in dB, 10 log10(R^2 / MSE) with the MSE over every pixel and channel
// (as skimage's peak_signal_noise_ratio); +infinity for identical images.
double Psnr(const cv::Mat& a, const cv::Mat& b, double data_range);

}  // namespace flawforge::metrics
