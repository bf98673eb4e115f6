#include "flawforge/fit/photo.h"

#include <algorithm>
#include <cmath>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/metrics/ssim.h"
#include "flawforge/util/error.h"

namespace flawforge::fit {
namespace {

std::string SizeText(const cv::Mat& m) {
  return std::to_string(m.cols) + "x" + std::to_string(m.rows) + "x" + std::to_string(m.channels());
}

cv::Mat ToFloat(const cv::Mat& m) {
  if (m.depth() == CV_32F) return m;
  cv::Mat f;
  m.convertTo(f, CV_32F);
  return f;
}

// Both images zeroed outside `mask` (copies; the inputs are untouched).
void ZeroOutside(const cv::Mat& mask, cv::Mat* a, cv::Mat* b) {
  cv::Mat za(a->size(), a->type(), cv::Scalar::all(0)),
      zb(b->size(), b->type(), cv::Scalar::all(0));
  a->copyTo(za, mask);
  b->copyTo(zb, mask);
  *a = za;
  *b = zb;
}

// Phase correlation of two grey images (OpenCV 4.6's cv::phaseCorrelate
// flips the sign and loses the peak with a window on some inputs): high-pass
// filtered, Hann window, normalised cross-power spectrum, the inverse's peak
// refined by a parabola through its neighbours along each axis.
Alignment PhaseCorrelate(const cv::Mat& reference, const cv::Mat& photo) {
  cv::Mat window;
  cv::createHanningWindow(window, reference.size(), CV_64F);
  const auto prepare = [&](const cv::Mat& im) {
    cv::Mat d;
    im.convertTo(d, CV_64F);
    // High-pass first: a flat area times the window would otherwise be the
    // same in both images and pin the peak at zero shift.
    cv::Mat low;
    const double sigma = std::max(2.0, std::min(im.rows, im.cols) / 16.0);
    cv::GaussianBlur(d, low, cv::Size(), sigma, sigma, cv::BORDER_REFLECT);
    d = (d - low).mul(window);
    cv::Mat spectrum;
    cv::dft(d, spectrum, cv::DFT_COMPLEX_OUTPUT);
    return spectrum;
  };
  const cv::Mat fa = prepare(reference), fb = prepare(photo);
  cv::Mat cross;
  cv::mulSpectrums(fb, fa, cross, 0, /*conjB=*/true);
  std::vector<cv::Mat> re_im;
  cv::split(cross, re_im);
  cv::Mat magnitude;
  cv::magnitude(re_im[0], re_im[1], magnitude);
  magnitude += 1e-12;
  re_im[0] /= magnitude;
  re_im[1] /= magnitude;
  cv::merge(re_im, cross);
  cv::Mat corr;
  cv::dft(cross, corr, cv::DFT_INVERSE | cv::DFT_REAL_OUTPUT | cv::DFT_SCALE);
  cv::Point peak;
  double peak_value = 0.0;
  cv::minMaxLoc(corr, nullptr, &peak_value, nullptr, &peak);
  const int w = corr.cols, h = corr.rows;
  const auto at = [&](int x, int y) { return corr.at<double>((y + h) % h, (x + w) % w); };
  // Sub-pixel offset of a parabola through (-1, l), (0, c), (1, r).
  const auto refine = [](double l, double c, double r) {
    const double den = l - 2 * c + r;
    return std::abs(den) > 1e-15 ? std::clamp(0.5 * (l - r) / den, -0.5, 0.5) : 0.0;
  };
  double x = peak.x + refine(at(peak.x - 1, peak.y), peak_value, at(peak.x + 1, peak.y));
  double y = peak.y + refine(at(peak.x, peak.y - 1), peak_value, at(peak.x, peak.y + 1));
  if (x > w / 2.0) x -= w;
  if (y > h / 2.0) y -= h;
  Alignment out;
  out.shift_px = cv::Point2d(x, y);
  out.response = peak_value;
  return out;
}

}  // namespace

cv::Mat LoadPhoto(const std::string& path) {
  const cv::Mat raw = image::Read(path);
  // 8-bit files are display-referred (sRGB); 16-bit and float ones come from
  // raw converters or the renderer and are linear.
  const image::ColorSpace encoding =
      raw.depth() == CV_8U ? image::ColorSpace::kSrgb : image::ColorSpace::kLinear;
  return ToFloat(image::RawToLinear(raw, encoding, path));
}

cv::Mat MatchChannels(const cv::Mat& image, int channels) {
  FF_CHECK(channels == 1 || channels == 3);
  cv::Mat f = ToFloat(image);
  if (f.channels() == channels) return f;
  FF_CHECK_MSG(f.channels() == 1 || f.channels() == 3, "channels: " << f.channels());
  cv::Mat out;
  if (channels == 1) {
    // Rec. 709 luminance of linear BGR.
    cv::transform(f, out, cv::Matx13f(0.0722f, 0.7152f, 0.2126f));
  } else {
    cv::merge(std::vector<cv::Mat>{f, f, f}, out);
  }
  return out;
}

Loss ParseLoss(const std::string& name) {
  if (name == "ssim") return Loss::kSsim;
  if (name == "l1") return Loss::kL1;
  if (name == "l2") return Loss::kL2;
  if (name == "ms_ssim") return Loss::kMsSsim;
  throw Error("unknown loss '" + name + "'", {}, "use one of: ssim, l1, l2, ms_ssim");
}

const char* LossName(Loss loss) {
  switch (loss) {
    case Loss::kSsim:
      return "ssim";
    case Loss::kL1:
      return "l1";
    case Loss::kL2:
      return "l2";
    case Loss::kMsSsim:
      return "ms_ssim";
  }
  return "?";
}

double ImageLoss(Loss loss, const cv::Mat& render, const cv::Mat& photo, const cv::Mat& mask,
                 ThreadPool* pool) {
  if (render.size() != photo.size() || render.channels() != photo.channels()) {
    throw Error("render (" + SizeText(render) + ") and photo (" + SizeText(photo) +
                    ") differ in size or channels",
                {}, "give a photo of the render's size (the scene's camera width_px x height_px)");
  }
  if (!mask.empty() && (mask.size() != render.size() || mask.type() != CV_8UC1)) {
    throw Error("the mask (" + SizeText(mask) +
                    ") is not an 8-bit grey image of the render's size (" + SizeText(render) + ")",
                {}, "give a grey 8-bit mask of the photo's size");
  }
  cv::Mat r = ToFloat(render), p = ToFloat(photo);
  const double total = static_cast<double>(r.total());
  const double count = mask.empty() ? total : static_cast<double>(cv::countNonZero(mask));
  if (count == 0) throw Error("the loss mask is empty", {}, "give a mask with non-zero pixels");

  switch (loss) {
    case Loss::kL1:
    case Loss::kL2: {
      cv::Mat d;
      cv::absdiff(r, p, d);
      if (loss == Loss::kL2) d = d.mul(d);
      const cv::Scalar m = cv::mean(d, mask.empty() ? cv::noArray() : cv::InputArray(mask));
      double s = 0.0;
      for (int c = 0; c < r.channels(); ++c) s += m[c];
      return s / r.channels();
    }
    case Loss::kSsim:
    case Loss::kMsSsim: {
      const int min_side = loss == Loss::kSsim ? metrics::kSsimWindow : metrics::kSsimWindow * 16;
      if (std::min(r.rows, r.cols) < min_side) {
        throw Error(std::string("images of ") + SizeText(r) + " are too small for the " +
                        LossName(loss) + " loss",
                    {},
                    "use images of at least " + std::to_string(min_side) +
                        " px a side, or the l1 / l2 loss");
      }
      if (!mask.empty()) ZeroOutside(mask, &r, &p);
      const double s =
          loss == Loss::kSsim ? metrics::Ssim(r, p, 1.0, pool) : metrics::MsSsim(r, p, 1.0, pool);
      return (1.0 - s) * total / count;
    }
  }
  return 0.0;
}

double ExposureGain(const cv::Mat& render, const cv::Mat& photo, const cv::Mat& mask) {
  FF_CHECK(render.size() == photo.size() && render.channels() == photo.channels());
  const cv::Mat r = ToFloat(render), p = ToFloat(photo);
  cv::InputArray m = mask.empty() ? cv::noArray() : cv::InputArray(mask);
  const cv::Scalar rp = cv::mean(r.mul(p), m), rr = cv::mean(r.mul(r), m);
  double num = 0.0, den = 0.0;
  for (int c = 0; c < r.channels(); ++c) {
    num += rp[c];
    den += rr[c];
  }
  if (!(den > 0.0)) return 1.0;
  return std::max(0.0, num / den);
}

Alignment EstimateShift(const cv::Mat& reference, const cv::Mat& photo, double max_shift_px,
                        const std::string& what) {
  if (reference.size() != photo.size()) {
    throw Error("cannot align " + what + " (" + SizeText(photo) + ") with a render of " +
                    SizeText(reference),
                {}, "give a photo of the render's size");
  }
  const Alignment out = PhaseCorrelate(MatchChannels(reference, 1), MatchChannels(photo, 1));
  if (std::abs(out.shift_px.x) > max_shift_px || std::abs(out.shift_px.y) > max_shift_px) {
    char text[160];
    std::snprintf(text, sizeof(text),
                  "aligning %s found a shift of (%.2f, %.2f) px, beyond the %.3g px allowed",
                  what.c_str(), out.shift_px.x, out.shift_px.y, max_shift_px);
    throw Error(text, {},
                "check that the scene's camera matches the photo, raise fit.align.max_shift_px, "
                "or turn alignment off");
  }
  return out;
}

cv::Mat ApplyAlignment(const cv::Mat& photo, const Alignment& alignment, cv::Mat* valid) {
  const cv::Matx23d m(1, 0, -alignment.shift_px.x, 0, 1, -alignment.shift_px.y);
  cv::Mat out;
  cv::warpAffine(photo, out, m, photo.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                 cv::Scalar::all(0));
  if (valid != nullptr) {
    cv::Mat ones(photo.size(), CV_32F, cv::Scalar(1)), moved;
    cv::warpAffine(ones, moved, m, photo.size(), cv::INTER_LINEAR, cv::BORDER_CONSTANT,
                   cv::Scalar(0));
    // A pixel partly interpolated from beyond the border is not valid.
    *valid = moved >= 0.999f;
  }
  return out;
}

cv::Mat SideBySide(const std::vector<cv::Mat>& images) {
  std::vector<cv::Mat> tiles;
  for (const cv::Mat& im : images) {
    FF_CHECK(!im.empty() && im.rows == images.front().rows);
    cv::Mat c = MatchChannels(im, 3);
    cv::Mat clipped = cv::max(cv::min(c, 1.0), 0.0);
    tiles.push_back(image::ToFixed(clipped, 8, image::ColorSpace::kSrgb));
  }
  cv::Mat out;
  cv::hconcat(tiles, out);
  return out;
}

}  // namespace flawforge::fit
