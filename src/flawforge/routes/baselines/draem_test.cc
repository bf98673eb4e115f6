#include "flawforge/routes/baselines/draem.h"

#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <memory>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/photo/input.h"
#include "flawforge/photo/route.h"
#include "flawforge/testing/test_util.h"

namespace flawforge::baselines {
namespace {

// A smooth colour base image in (0, 1), not flat, so copies are detectable.
cv::Mat TestBase(cv::Size size, int channels) {
  cv::Mat base(size, CV_32FC(channels));
  for (int y = 0; y < size.height; ++y) {
    float* p = base.ptr<float>(y);
    for (int x = 0; x < size.width; ++x) {
      for (int c = 0; c < channels; ++c) {
        p[x * channels + c] = 0.2f + 0.6f * static_cast<float>((x * 7 + y * 3 + c * 50) % 97) / 97;
      }
    }
  }
  return base;
}

cv::Mat TestTexture(cv::Size size, int channels) {
  cv::Mat t(size, CV_8UC(channels));
  cv::randu(t, 0, 256);  // OpenCV's own fixed-seed RNG: deterministic per process
  return t;
}

bool PixelEqual(const cv::Mat& a, const cv::Mat& b, int y, int x) {
  return std::memcmp(a.ptr(y, x), b.ptr(y, x), a.elemSize()) == 0;
}

DraemOptions Parse(const std::string& yaml) {
  const recipe::Dict d = recipe::Dict::Parse(yaml, "r.yaml");
  DraemOptions o = ParseDraemOptions(d, "");
  d.ReportUnused();
  return o;
}

TEST(Draem, MaskFractionIsSane) {
  const cv::Mat base = TestBase({128, 96}, 3);
  const cv::Mat tex = TestTexture({50, 40}, 3);
  const DraemOptions o;
  double sum = 0;
  int with_anomaly = 0;
  DraemScratch scratch;
  for (int i = 0; i < 60; ++i) {
    const DraemResult r = DraemAugment(base, tex, o, Rng(1, i, Stream::kBaseline), {}, &scratch);
    ASSERT_EQ(r.mask.type(), CV_8UC1);
    const int on = cv::countNonZero(r.mask);
    EXPECT_EQ(on + cv::countNonZero(r.mask == 0), r.mask.total()) << "mask not binary";
    sum += static_cast<double>(on) / r.mask.total();
    with_anomaly += r.has_anomaly ? 1 : 0;
  }
  const double mean = sum / 60;
  // Noise in [-1, 1] with std ~0.3 thresholded at 0.5: a few to ~30 %.
  EXPECT_GT(mean, 0.02);
  EXPECT_LT(mean, 0.35);
  EXPECT_GT(with_anomaly, 30);
}

TEST(Draem, BlendIsExactInsideAndBitIdenticalOutside) {
  for (const int channels : {1, 3}) {
    const cv::Mat base = TestBase({96, 80}, channels);
    const cv::Mat tex = TestTexture({70, 90}, 3);
    const DraemOptions o;
    int inside = 0, outside = 0;
    for (int i = 0; i < 10; ++i) {
      const DraemResult r = DraemAugment(base, tex, o, Rng(2, i, Stream::kBaseline));
      ASSERT_EQ(r.image.type(), base.type());
      if (!r.has_anomaly) continue;
      ASSERT_EQ(r.texture.type(), base.type());
      const float beta = static_cast<float>(r.params.at("beta").get<double>());
      for (int y = 0; y < base.rows; ++y) {
        for (int x = 0; x < base.cols; ++x) {
          if (r.mask.at<uint8_t>(y, x) == 0) {
            EXPECT_TRUE(PixelEqual(r.image, base, y, x));
            ++outside;
            continue;
          }
          ++inside;
          for (int c = 0; c < channels; ++c) {
            const float m = 1.0f;
            const float b = base.ptr<float>(y)[x * channels + c];
            const float t = r.texture.ptr<float>(y)[x * channels + c];
            const float expected = b * (1 - m) + (1 - beta) * t * m + beta * b * m;
            ASSERT_EQ(r.image.ptr<float>(y)[x * channels + c], expected);
          }
        }
      }
    }
    EXPECT_GT(inside, 100);
    EXPECT_GT(outside, 100);
  }
}

TEST(Draem, TextureIsTheDecodedSourceWithoutOps) {
  const cv::Mat base = TestBase({64, 48}, 3);
  const cv::Mat tex = TestTexture({64, 48}, 3);  // same size: no resampling
  const DraemOptions o = Parse("num_augment_ops: 0\nmin_component_area_px: 0\n");
  const DraemResult r = DraemAugment(base, tex, o, Rng(3, 0, Stream::kBaseline));
  ASSERT_TRUE(r.has_anomaly);
  for (int y = 0; y < 48; y += 5) {
    for (int x = 0; x < 64; x += 3) {
      for (int c = 0; c < 3; ++c) {
        const float code = tex.ptr<uint8_t>(y)[x * 3 + c];
        EXPECT_EQ(r.texture.ptr<float>(y)[x * 3 + c], image::SrgbToLinear(code / 255.0f));
      }
    }
  }
}

TEST(Draem, InvertOpInvertsTheCodes) {
  const cv::Mat base = TestBase({32, 32}, 1);
  const cv::Mat tex = TestTexture({32, 32}, 1);
  const DraemOptions o = Parse("augment_ops: [invert]\nnum_augment_ops: 1\n");
  for (int i = 0; i < 20; ++i) {
    const DraemResult r = DraemAugment(base, tex, o, Rng(4, i, Stream::kBaseline));
    if (!r.has_anomaly) continue;
    EXPECT_EQ(r.params["ops"][0]["op"], "invert");
    EXPECT_EQ(r.texture.at<float>(5, 7),
              image::SrgbToLinear((255 - tex.at<uint8_t>(5, 7)) / 255.0f));
    return;
  }
  FAIL() << "no sample had an anomaly";
}

TEST(Draem, ComponentsRespectMinimumAreaAndCoverTheMask) {
  const cv::Mat base = TestBase({128, 128}, 1);
  const cv::Mat tex = TestTexture({128, 128}, 1);
  const DraemOptions o = Parse("min_component_area_px: 40\nscale_exponent: {choice: [4, 5]}\n");
  for (int i = 0; i < 10; ++i) {
    const DraemResult r = DraemAugment(base, tex, o, Rng(5, i, Stream::kBaseline));
    if (!r.has_anomaly) continue;
    int64_t total = 0;
    for (const auto& comp : r.components) {
      EXPECT_GE(comp.area_px, 40);
      EXPECT_EQ(cv::countNonZero(r.labels(comp.bbox) == comp.label), comp.area_px);
      total += comp.area_px;
    }
    EXPECT_EQ(total, cv::countNonZero(r.mask));
    EXPECT_EQ(cv::countNonZero(r.labels), total);
  }
}

TEST(Draem, ProbabilityAndDeterminism) {
  const cv::Mat base = TestBase({48, 48}, 3);
  const cv::Mat tex = TestTexture({48, 48}, 3);
  const DraemOptions never = Parse("anomaly_probability: 0\n");
  const DraemResult none = DraemAugment(base, tex, never, Rng(6, 0, Stream::kBaseline));
  EXPECT_FALSE(none.has_anomaly);
  EXPECT_EQ(cv::norm(none.image, base, cv::NORM_INF), 0.0);
  EXPECT_EQ(cv::countNonZero(none.mask), 0);

  const DraemOptions half = Parse("anomaly_probability: 0.5\n");
  int drawn = 0;
  for (int i = 0; i < 400; ++i) drawn += DraemDrawsAnomaly(half, Rng(6, i, Stream::kBaseline));
  EXPECT_GT(drawn, 150);
  EXPECT_LT(drawn, 250);

  const DraemOptions o;
  const DraemResult a = DraemAugment(base, tex, o, Rng(6, 9, Stream::kBaseline));
  const DraemResult b = DraemAugment(base, tex, o, Rng(6, 9, Stream::kBaseline));
  EXPECT_EQ(cv::norm(a.image, b.image, cv::NORM_INF), 0.0);
  EXPECT_EQ(a.params, b.params);
}

TEST(Draem, BadRecipeValuesNameTheirLocation) {
  struct Case {
    std::string yaml, field;
  };
  const Case cases[] = {
      {"beta: 0.3\nthreshold: 1.5\n", "threshold"},
      {"beta: {uniform: [0, 2]}\n", "beta"},
      {"anomaly_probability: -0.1\n", "anomaly_probability"},
      {"scale_exponent: {choice: [0, 12]}\n", "scale_exponent"},
      {"augment_ops: [invert, blur]\n", "augment_ops"},
      {"num_augment_ops: 7\n", "num_augment_ops"},
      {"min_component_area_px: -1\n", "min_component_area_px"},
  };
  for (const Case& c : cases) {
    try {
      Parse(c.yaml);
      ADD_FAILURE() << "accepted: " << c.yaml;
    } catch (const Error& e) {
      EXPECT_EQ(e.field(), c.field) << c.yaml;
      const std::string line = c.field == "threshold" ? "r.yaml:2" : "r.yaml:1";
      EXPECT_NE(e.where().find(line), std::string::npos) << e.Format();
    }
  }
  EXPECT_THROW(Parse("anomaly_color_space: rgb\n"), Error);
  EXPECT_THROW(Parse("treshold: 0.5\n"), Error);  // unknown key
}

std::shared_ptr<photo::InputSource> BuiltinInput(int w, int h) {
  photo::InputOptions in;
  in.builtin.width = w;
  in.builtin.height = h;
  return std::make_shared<photo::InputSource>(in, 7);
}

// Checks a generated sample against its base image and its own records.
void CheckSample(const dataset::Sample& s, const cv::Mat& base) {
  ASSERT_EQ(s.image.size(), base.size());
  ASSERT_EQ(s.image.type(), base.type());
  ASSERT_EQ(s.masks.size(), s.defects.size());
  EXPECT_TRUE(s.depth_um.empty());
  const cv::Mat all = dataset::UnionMask(s);
  for (size_t k = 0; k < s.masks.size(); ++k) {
    const auto& m = s.masks[k];
    const auto& d = s.defects[k];
    ASSERT_EQ(m.type(), CV_8UC1);
    EXPECT_EQ(d.type, "draem");
    EXPECT_EQ(d.instance, static_cast<int>(k));
    EXPECT_TRUE(std::isnan(d.max_depth_um));
    EXPECT_TRUE(std::isnan(d.mean_depth_um));
    EXPECT_EQ(d.area_px, cv::countNonZero(m));
    EXPECT_EQ(d.bbox, cv::boundingRect(m));
    EXPECT_GE(d.area_px, 16);
  }
  for (int y = 0; y < base.rows; ++y) {
    for (int x = 0; x < base.cols; ++x) {
      if (all.at<uint8_t>(y, x) == 0) {
        ASSERT_TRUE(PixelEqual(s.image, base, y, x)) << x << "," << y;
      }
    }
  }
}

TEST(DraemGenerator, EndToEndWithBuiltinInput) {
  for (const std::string source : {"input", "procedural"}) {
    dataset::GeneratorContext ctx;
    ctx.seed = 7;
    const auto input = BuiltinInput(96, 64);
    const recipe::Dict d = recipe::Dict::Parse("anomaly_source: " + source + "\n", "r.yaml");
    const auto gen = photo::MakePhotoGenerator("draem", d, ctx, input);
    d.ReportUnused();
    int with_defects = 0;
    for (int64_t i = 0; i < 8; ++i) {
      const dataset::Sample s = gen->Generate(i);
      EXPECT_EQ(s.index, i);
      EXPECT_EQ(s.params.at("generator"), "draem");
      CheckSample(s, input->Load(i).linear);
      with_defects += s.defects.empty() ? 0 : 1;
      const dataset::Sample again = gen->Generate(i);
      EXPECT_EQ(cv::norm(s.image, again.image, cv::NORM_INF), 0.0);
      EXPECT_EQ(s.defects.size(), again.defects.size());
    }
    EXPECT_GT(with_defects, 3) << source;
  }
}

TEST(DraemGenerator, TexturesFromAFolder) {
  testing::ScratchDir dir;
  for (int k = 0; k < 2; ++k) {
    cv::Mat t = TestTexture({40 + 10 * k, 30}, 3);
    image::Write((dir / ("t" + std::to_string(k) + ".png")).string(), t);
  }
  dataset::GeneratorContext ctx;
  ctx.seed = 1;
  const auto input = BuiltinInput(64, 64);
  ctx.base_dir = dir.path().string();
  const recipe::Dict d = recipe::Dict::Parse("anomaly_source: .\nbeta: 0\n", "r.yaml");
  const auto gen = photo::MakePhotoGenerator("draem", d, ctx, input);
  bool saw = false;
  for (int64_t i = 0; i < 6; ++i) {
    const dataset::Sample s = gen->Generate(i);
    CheckSample(s, input->Load(i).linear);
    if (!s.defects.empty()) {
      EXPECT_NE(s.params.at("texture").get<std::string>().find(".png"), std::string::npos);
      saw = true;
    }
  }
  EXPECT_TRUE(saw);

  const recipe::Dict missing =
      recipe::Dict::Parse("beta: 0.1\nanomaly_source: no_such_folder\n", "r.yaml");
  try {
    photo::MakePhotoGenerator("draem", missing, ctx, input);
    ADD_FAILURE() << "missing folder accepted";
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("r.yaml:2"), std::string::npos) << e.Format();
  }
}

}  // namespace
}  // namespace flawforge::baselines
