#include "flawforge/metrics/ssim.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <fstream>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/rng.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::metrics {
namespace {

namespace fs = std::filesystem;

// A smooth pattern plus noise, deterministic; `type` CV_8UC1/3 or CV_32FC1/3.
cv::Mat Pattern(int rows, int cols, int type, uint64_t seed, double phase) {
  cv::Mat f(rows, cols, CV_MAKETYPE(CV_32F, CV_MAT_CN(type)));
  Rng rng(seed, 0, Stream::kUser);
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      for (int ch = 0; ch < f.channels(); ++ch) {
        const double v = 0.5 + 0.3 * std::sin(0.21 * c + phase + ch) * std::cos(0.17 * r - ch) +
                         0.1 * (rng.Uniform() - 0.5);
        f.ptr<float>(r)[c * f.channels() + ch] = static_cast<float>(std::clamp(v, 0.0, 1.0));
      }
    }
  }
  if (CV_MAT_DEPTH(type) == CV_32F) return f;
  cv::Mat out;
  f.convertTo(out, type, 255.0);
  return out;
}

// Writes raw little-endian pixels (row-major, channels interleaved as stored).
void WriteRaw(const fs::path& path, const cv::Mat& m) {
  std::ofstream out(path, std::ios::binary);
  for (int r = 0; r < m.rows; ++r) {
    out.write(m.ptr<char>(r), static_cast<std::streamsize>(m.cols * m.elemSize()));
  }
}

const char* Python() {
  const char* p = std::getenv("FF_PYTHON");
  return p != nullptr ? p : "/usr/bin/python3";
}

// skimage's values for pairs of raw files: lines "ssim psnr".
std::vector<std::pair<double, double>> SkimageReference(const fs::path& dir,
                                                        const std::string& cases) {
  const fs::path script = dir / "ref.py";
  std::ofstream(script) << R"py(
import sys, numpy as np
from skimage.metrics import structural_similarity, peak_signal_noise_ratio
d = sys.argv[1]
for line in open(d + '/cases.txt'):
    a, b, dtype, rows, cols, ch, rng = line.split()
    rows, cols, ch, rng = int(rows), int(cols), int(ch), float(rng)
    shape = (rows, cols, ch) if ch > 1 else (rows, cols)
    x = np.fromfile(d + '/' + a, dtype=dtype).reshape(shape)
    y = np.fromfile(d + '/' + b, dtype=dtype).reshape(shape)
    s = structural_similarity(x, y, gaussian_weights=True, sigma=1.5,
                              use_sample_covariance=False, data_range=rng,
                              channel_axis=-1 if ch > 1 else None)
    p = peak_signal_noise_ratio(x, y, data_range=rng)
    print('%.12f %.12f' % (s, p))
)py";
  std::ofstream(dir / "cases.txt") << cases;
  const fs::path out = dir / "ref.txt";
  const std::string cmd = std::string("timeout 60 ") + Python() + " " + script.string() + " " +
                          dir.string() + " > " + out.string();
  EXPECT_EQ(std::system(cmd.c_str()), 0)
      << "needs scikit-image for " << Python() << " (scripts/setup installs python3-skimage)";
  std::vector<std::pair<double, double>> ref;
  std::ifstream in(out);
  double s = 0, p = 0;
  while (in >> s >> p) ref.emplace_back(s, p);
  return ref;
}

TEST(Ssim, MatchesSkimage) {
  testing::ScratchDir dir;
  struct Case {
    int type;
    double range;
    int rows = 64, cols = 80;
  };
  const std::vector<Case> cases = {
      {CV_8UC1, 255.0}, {CV_8UC3, 255.0},         {CV_32FC1, 1.0},         {CV_32FC3, 1.0},
      {CV_32FC1, 2.0},  {CV_8UC1, 255.0, 11, 11}, {CV_8UC1, 255.0, 37, 19}};
  std::string list;
  std::vector<std::pair<cv::Mat, cv::Mat>> pairs;
  for (size_t i = 0; i < cases.size(); ++i) {
    const Case& c = cases[i];
    cv::Mat a = Pattern(c.rows, c.cols, c.type, 1 + i, 0.0);
    cv::Mat b = Pattern(c.rows, c.cols, c.type, 100 + i, 0.4);
    const std::string na = "a" + std::to_string(i) + ".raw", nb = "b" + std::to_string(i) + ".raw";
    WriteRaw(dir / na, a);
    WriteRaw(dir / nb, b);
    list += na + " " + nb + " " + (CV_MAT_DEPTH(c.type) == CV_8U ? "uint8" : "float32") + " " +
            std::to_string(c.rows) + " " + std::to_string(c.cols) + " " +
            std::to_string(CV_MAT_CN(c.type)) + " " + std::to_string(c.range) + "\n";
    pairs.emplace_back(a, b);
  }
  const auto ref = SkimageReference(dir.path(), list);
  ASSERT_EQ(ref.size(), cases.size());
  ThreadPool pool(3);
  for (size_t i = 0; i < cases.size(); ++i) {
    const auto& [a, b] = pairs[i];
    const double s1 = Ssim(a, b, cases[i].range);
    const double s3 = Ssim(a, b, cases[i].range, &pool);
    EXPECT_NEAR(s1, ref[i].first, 1e-4) << "case " << i;
    EXPECT_EQ(s1, s3) << "thread count changed the value, case " << i;
    EXPECT_NEAR(Psnr(a, b, cases[i].range), ref[i].second, 1e-5) << "case " << i;
    // Not trivially close to 1: the pairs differ.
    EXPECT_LT(ref[i].first, 0.95);
  }
}

TEST(Ssim, IdentityAndSymmetry) {
  const cv::Mat a = Pattern(40, 50, CV_32FC1, 3, 0.0), b = Pattern(40, 50, CV_32FC1, 4, 1.0);
  EXPECT_NEAR(Ssim(a, a, 1.0), 1.0, 1e-6);
  EXPECT_NEAR(Ssim(a, b, 1.0), Ssim(b, a, 1.0), 1e-7);
  EXPECT_TRUE(std::isinf(Psnr(a, a, 1.0)));
  // A shifted copy scores below the identical one but well above the unrelated one.
  cv::Mat shifted;
  cv::Mat m = (cv::Mat_<double>(2, 3) << 1, 0, 1, 0, 1, 0);
  cv::warpAffine(a, shifted, m, a.size(), cv::INTER_NEAREST, cv::BORDER_REFLECT);
  const double s = Ssim(a, shifted, 1.0);
  EXPECT_LT(s, 1.0);
  EXPECT_GT(s, Ssim(a, b, 1.0));
}

TEST(Ssim, BadInputIsError) {
  const cv::Mat a = Pattern(20, 20, CV_8UC1, 1, 0), b = Pattern(20, 21, CV_8UC1, 1, 0);
  EXPECT_THROW(Ssim(a, b, 255), Error);
  EXPECT_THROW(Ssim(a, a, 0.0), Error);
  EXPECT_THROW(Ssim(a(cv::Rect(0, 0, 10, 20)), a(cv::Rect(0, 0, 10, 20)), 255), Error);
  cv::Mat f;
  a.convertTo(f, CV_32F);
  EXPECT_THROW(Ssim(a, f, 255), Error);
  EXPECT_THROW(MsSsim(a, a, 255), Error);  // smaller than 176 x 176
}

TEST(MsSsim, IdentityOrderAndChannels) {
  const cv::Mat a = Pattern(192, 200, CV_32FC1, 5, 0.0);
  EXPECT_NEAR(MsSsim(a, a, 1.0), 1.0, 1e-6);
  cv::Mat noisy = a.clone(), noisier = a.clone();
  Rng rng(9, 0, Stream::kUser);
  for (int r = 0; r < a.rows; ++r) {
    for (int c = 0; c < a.cols; ++c) {
      const float n = static_cast<float>(rng.Normal());
      noisy.at<float>(r, c) += 0.02f * n;
      noisier.at<float>(r, c) += 0.08f * n;
    }
  }
  const double m1 = MsSsim(a, noisy, 1.0), m2 = MsSsim(a, noisier, 1.0);
  EXPECT_LT(m1, 1.0);
  EXPECT_LT(m2, m1);
  // MS-SSIM forgives fine noise more than single-scale SSIM does.
  EXPECT_GT(m2, Ssim(a, noisier, 1.0));
  // Colour = mean over channels: three copies of one plane give that plane's value.
  cv::Mat a3, n3;
  cv::merge(std::vector<cv::Mat>{a, a, a}, a3);
  cv::merge(std::vector<cv::Mat>{noisy, noisy, noisy}, n3);
  EXPECT_NEAR(MsSsim(a3, n3, 1.0), m1, 1e-9);
}

// The masked mean agrees with the plain one over the interior the plain one
// averages (the window never leaves the image there), ignores pixels more than
// the window's radius off the mask, and sees a difference under it.
TEST(MaskedSsim, AgreesWithSsimAndIgnoresTheBackdrop) {
  const cv::Mat a = Pattern(64, 80, CV_8UC1, 1, 0.0), b = Pattern(64, 80, CV_8UC1, 2, 0.4);
  cv::Mat interior(a.size(), CV_8UC1, cv::Scalar(0));
  interior(cv::Rect(kSsimWindow / 2, kSsimWindow / 2, a.cols - 2 * (kSsimWindow / 2),
                    a.rows - 2 * (kSsimWindow / 2)))
      .setTo(255);
  EXPECT_NEAR(MaskedSsim(a, b, interior, 255.0), Ssim(a, b, 255.0), 1e-5);
  EXPECT_NEAR(MaskedSsim(a, a, interior, 255.0), 1.0, 1e-6);

  cv::Mat centre(a.size(), CV_8UC1, cv::Scalar(0));
  centre(cv::Rect(30, 24, 20, 16)).setTo(255);
  cv::Mat c = a.clone(), d = a.clone();
  c(cv::Rect(0, 0, 20, 64)).setTo(0);  // > 5 px off the mask: no effect
  EXPECT_DOUBLE_EQ(MaskedSsim(a, c, centre, 255.0), MaskedSsim(a, a, centre, 255.0));
  d(cv::Rect(34, 28, 8, 8)).setTo(0);  // under the mask: seen
  EXPECT_LT(MaskedSsim(a, d, centre, 255.0), 0.8);
}

TEST(MaskedSsim, BadMaskIsError) {
  const cv::Mat a = Pattern(32, 32, CV_8UC1, 1, 0.0);
  EXPECT_THROW(MaskedSsim(a, a, cv::Mat(32, 32, CV_8UC1, cv::Scalar(0)), 255.0), Error);
  EXPECT_THROW(MaskedSsim(a, a, cv::Mat(16, 32, CV_8UC1, cv::Scalar(255)), 255.0), Error);
  EXPECT_THROW(MaskedSsim(Pattern(32, 32, CV_8UC3, 1, 0.0), Pattern(32, 32, CV_8UC3, 1, 0.0),
                          cv::Mat(32, 32, CV_8UC1, cv::Scalar(255)), 255.0),
               Error);
}

}  // namespace
}  // namespace flawforge::metrics
