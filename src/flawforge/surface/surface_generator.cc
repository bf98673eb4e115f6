// The `surface` generator (route 1): defects grown as depth fields on a photo
// of a good part (or the built-in surface), shaded under the recipe's lights.
#include <algorithm>
#include <opencv2/core.hpp>

#include "flawforge/dataset/generator.h"
#include "flawforge/surface/defects.h"
#include "flawforge/surface/shading.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

// Everything the `surface:` section configures.
struct SurfaceOptions {
  // Lights and material of the shading.
  ShadingOptions shading;
  // The defect types and how many of each a sample gets.
  std::vector<DefectEntry> defects;
};

SurfaceOptions ParseSurfaceOptions(const recipe::Dict& section) {
  SurfaceOptions o;
  o.shading = ParseShadingOptions(section);
  if (section.Has("defects")) {
    for (const recipe::Dict& item : section.ChildList("defects")) {
      o.defects.push_back(ParseDefectEntry(item));
      if ((o.defects.back().weight >= 0) != (o.defects.front().weight >= 0)) {
        item.Fail("weight", "either every entry of surface.defects has a weight or none",
                  "give each entry a weight (a type mix) or remove them");
      }
    }
  } else {
    // Without a list the generator still makes what route 1 is for: one patch
    // of corrosion per sample with the corrosion defaults.
    o.defects.push_back(ParseDefectEntry(
        recipe::Dict::Parse("type: corrosion\n", section.file() + " (default surface.defects)")));
  }
  return o;
}

class SurfaceGenerator : public dataset::Generator {
 public:
  SurfaceGenerator(SurfaceOptions options, const dataset::GeneratorContext& context)
      : o_(std::move(options)), seed_(context.seed), input_(context.input) {
    FF_CHECK_MSG(input_ != nullptr, "the surface generator needs an input source");
    pixel_size_um_ = input_->options().pixel_size_um;
  }

  dataset::Sample Generate(int64_t index) const override {
    const uint64_t idx = static_cast<uint64_t>(index);
    surface::BaseImage base = input_->Load(index);
    dataset::Sample sample;
    sample.index = index;
    sample.image = base.linear;
    sample.pixel_size_um = pixel_size_um_;
    sample.source = base.source;
    sample.encoding = base.encoding;
    sample.bit_depth = base.bit_depth;
    const cv::Size size = sample.image.size();
    const cv::Rect image_rect(0, 0, size.width, size.height);
    const cv::Mat roi = input_->RoiMask(size);
    cv::Mat roi_points;  // filled on first need

    sample.depth_um = cv::Mat::zeros(size, CV_32FC1);
    const Rng placement(seed_, idx, Stream::kPlacement);
    const Rng defect_rng(seed_, idx, Stream::kDefect);
    const Rng tint_rng(seed_, idx, Stream::kNoise);
    const int64_t chosen = ChooseEntry(placement);
    for (size_t e = 0; e < o_.defects.size(); ++e) {
      const DefectEntry& entry = o_.defects[e];
      Rng prng = placement.Fork(e);
      int64_t count = std::max<int64_t>(0, entry.count.SampleInt(prng));
      if (chosen != -1) count = static_cast<int64_t>(e) == chosen ? std::max<int64_t>(1, count) : 0;
      for (int64_t k = 0; k < count; ++k) {
        DefectContext ctx;
        ctx.pixel_size_um = pixel_size_um_;
        ctx.center_px = PlaceCentre(prng, size, roi, &roi_points);
        const uint64_t sub = (static_cast<uint64_t>(e) << 32) | static_cast<uint64_t>(k);
        Rng rng = defect_rng.Fork(sub);
        DefectInstance inst = entry.model->Draw(ctx, rng);
        FF_CHECK(inst.depth_um.type() == CV_32FC1 && inst.depth_um.size() == inst.window.size());
        const cv::Rect clip = inst.window & image_rect;
        if (clip.empty()) continue;
        const cv::Mat local = inst.depth_um(clip - inst.window.tl());
        if (cv::countNonZero(local) == 0) continue;
        cv::Mat depth = cv::Mat::zeros(size, CV_32FC1);
        local.copyTo(depth(clip));
        cv::Mat mask = depth > 0.0f;
        if (const TintOptions* tint = entry.model->tint()) {
          ApplyTint(sample.image, clip, local, pixel_size_um_, *tint, tint_rng.Fork(sub));
        }
        cv::Mat combined = sample.depth_um(clip);  // a view: max in place
        cv::max(combined, local, combined);
        const int instance = static_cast<int>(sample.masks.size());
        sample.defects.push_back(dataset::MakeDefectRecord(instance, entry.type, mask, depth,
                                                           pixel_size_um_, std::move(inst.params)));
        sample.masks.push_back(std::move(mask));
      }
    }
    if (!sample.defects.empty()) {
      ShadeDefects(sample.image, sample.depth_um, pixel_size_um_, o_.shading);
    }
    sample.params = {{"generator", "surface"},
                     {"lights", LightsToJson(o_.shading.lights)},
                     {"num_defects", sample.defects.size()}};
    return sample;
  }

 private:
  // In a type mix (entries with weights), the one entry of this sample drawn
  // by weight; -1 without a mix, -2 for a mix whose weights are all 0.
  int64_t ChooseEntry(const Rng& placement) const {
    if (o_.defects.empty() || o_.defects.front().weight < 0) return -1;
    double total = 0.0;
    for (const DefectEntry& entry : o_.defects) total += entry.weight;
    if (total <= 0) return -2;
    Rng rng = placement.Fork(0xC0FFEEull << 32);
    double u = rng.Uniform() * total;
    for (size_t e = 0; e < o_.defects.size(); ++e) {
      u -= o_.defects[e].weight;
      if (u < 0) return static_cast<int64_t>(e);
    }
    return static_cast<int64_t>(o_.defects.size()) - 1;
  }

  // A defect centre: uniform over the image, or over the ROI when there is
  // one (rejection first; a uniform pick among ROI pixels when it is small).
  static cv::Point2d PlaceCentre(Rng& rng, cv::Size size, const cv::Mat& roi, cv::Mat* roi_points) {
    if (roi.empty()) return {rng.Uniform(0, size.width), rng.Uniform(0, size.height)};
    for (int attempt = 0; attempt < 32; ++attempt) {
      const cv::Point2d p(rng.Uniform(0, size.width), rng.Uniform(0, size.height));
      if (roi.at<uint8_t>(static_cast<int>(p.y), static_cast<int>(p.x)) != 0) return p;
    }
    if (roi_points->empty()) cv::findNonZero(roi, *roi_points);
    const auto i = static_cast<int>(rng.UniformInt(roi_points->total()));
    const cv::Point q = roi_points->at<cv::Point>(i);
    return {q.x + rng.Uniform(), q.y + rng.Uniform()};
  }

  SurfaceOptions o_;
  uint64_t seed_;
  std::shared_ptr<const surface::InputSource> input_;
  double pixel_size_um_ = 40.0;
};

std::unique_ptr<dataset::Generator> MakeSurfaceGenerator(const recipe::Dict& section,
                                                         const dataset::GeneratorContext& context) {
  return std::make_unique<SurfaceGenerator>(ParseSurfaceOptions(section), context);
}

}  // namespace

FF_REGISTER_GENERATOR("surface", MakeSurfaceGenerator);

}  // namespace flawforge::surface
