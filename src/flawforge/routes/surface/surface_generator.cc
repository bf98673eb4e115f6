// The `surface` generator (route 1): defects grown as depth fields on a photo
// of a good part (or the built-in surface), shaded under the recipe's lights.
#include "flawforge/routes/surface/surface_generator.h"

#include <algorithm>
#include <cmath>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/photo/route.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

SurfaceOptions ParseSurfaceOptions(const recipe::Dict& section) {
  SurfaceOptions o;
  o.shading = ParseShadingOptions(section);
  o.defect_free_fraction = section.GetDouble("defect_free_fraction", o.defect_free_fraction);
  o.decoy_fraction = section.GetDouble("decoy_fraction", o.decoy_fraction);
  section.Checked([&] { o.Check(); });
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
  if (o.decoy_fraction > 0 &&
      std::none_of(o.defects.begin(), o.defects.end(),
                   [](const DefectEntry& e) { return e.model->makes_decoys(); })) {
    section.Fail("decoy_fraction", "no entry of surface.defects draws decoys",
                 "use decoys with defects that move pixels (type: exemplar), or remove "
                 "decoy_fraction");
  }
  return o;
}

// Unit vector from the part toward the background at `p`: toward the centroid
// of the background pixels (beyond the image border included) within a few
// pixels, so a straight edge gives its normal and a corner its diagonal.
cv::Point2d OutwardNormal(const cv::Mat& part, cv::Point2d p) {
  constexpr int kReach = 6;
  const int cx = static_cast<int>(p.x), cy = static_cast<int>(p.y);
  cv::Point2d sum(0, 0);
  for (int dy = -kReach; dy <= kReach; ++dy) {
    for (int dx = -kReach; dx <= kReach; ++dx) {
      if (dx * dx + dy * dy > kReach * kReach) continue;
      const int x = cx + dx, y = cy + dy;
      const bool inside = x >= 0 && y >= 0 && x < part.cols && y < part.rows;
      if (inside && (part.empty() || part.at<uint8_t>(y, x) != 0)) continue;
      sum += cv::Point2d(dx, dy);
    }
  }
  const double len = std::hypot(sum.x, sum.y);
  return len > 0 ? sum / len : cv::Point2d(0, -1);
}

// Pixels of the part's outline (CV_8UC1): part pixels with a 4-neighbour off
// the part, the image border counting as off the part.
cv::Mat Outline(const cv::Mat& foreground, cv::Size size) {
  cv::Mat part = foreground.empty() ? cv::Mat(size, CV_8UC1, cv::Scalar(255)) : foreground;
  cv::Mat padded, eroded;
  cv::copyMakeBorder(part, padded, 1, 1, 1, 1, cv::BORDER_CONSTANT, cv::Scalar(0));
  cv::erode(padded, eroded, cv::getStructuringElement(cv::MORPH_CROSS, cv::Size(3, 3)), {-1, -1}, 1,
            cv::BORDER_CONSTANT, cv::Scalar(0));
  return (padded & ~eroded)(cv::Rect(1, 1, size.width, size.height));
}

// Applies an instance's albedo gain and replacement to `image` inside `clip`
// (`local` is clip in window coordinates).
void ApplyAlbedo(cv::Mat& image, const cv::Rect& clip, const cv::Rect& local,
                 const DefectInstance& inst) {
  const int channels = image.channels();
  for (int y = 0; y < clip.height; ++y) {
    float* px = image.ptr<float>(clip.y + y) + clip.x * channels;
    const float* gain =
        inst.albedo_gain.empty() ? nullptr : inst.albedo_gain.ptr<float>(local.y + y) + local.x;
    const float* cover =
        inst.coverage.empty() ? nullptr : inst.coverage.ptr<float>(local.y + y) + local.x;
    const float* rep = inst.replacement.empty()
                           ? nullptr
                           : inst.replacement.ptr<float>(local.y + y) + local.x * channels;
    for (int x = 0; x < clip.width; ++x) {
      for (int c = 0; c < channels; ++c) {
        float& v = px[x * channels + c];
        if (gain != nullptr && gain[x] != 1.0f) v = std::clamp(v * gain[x], 0.0f, 1.0f);
        if (cover != nullptr && cover[x] > 0.0f) {
          v = std::clamp(v + cover[x] * (rep[x * channels + c] - v), 0.0f, 1.0f);
        }
      }
    }
  }
}

class SurfaceGenerator : public dataset::Generator {
 public:
  SurfaceGenerator(SurfaceOptions options, const dataset::GeneratorContext& context,
                   std::shared_ptr<const photo::InputSource> input, std::string name)
      : o_(std::move(options)),
        seed_(context.seed),
        input_(std::move(input)),
        name_(std::move(name)) {
    FF_CHECK_MSG(input_ != nullptr, "the surface generator needs an input source");
    pixel_size_um_ = input_->options().pixel_size_um;
    // An offset of the sequence that picks the defect-free samples, from the seed.
    defect_free_offset_ = Rng(seed_, 0, Stream::kPlacement).Fork(kDefectFreeFork).Uniform();
    for (const DefectEntry& e : o_.defects) has_depth_ = has_depth_ || e.model->has_depth();
  }

  dataset::Sample Generate(int64_t index) const override {
    const uint64_t idx = static_cast<uint64_t>(index);
    photo::BaseImage base = input_->Load(index);
    dataset::Sample sample;
    sample.index = index;
    sample.image = base.linear;
    sample.pixel_size_um = pixel_size_um_;
    sample.source = base.source;
    sample.encoding = base.encoding;
    sample.bit_depth = base.bit_depth;
    const cv::Size size = sample.image.size();
    const cv::Rect image_rect(0, 0, size.width, size.height);
    if (has_depth_) sample.depth_um = cv::Mat::zeros(size, CV_32FC1);
    sample.params = {{"generator", name_}};
    if (!o_.shading.lights.empty()) sample.params["lights"] = LightsToJson(o_.shading.lights);
    if (DefectFree(idx)) {
      sample.params["num_defects"] = 0;
      sample.params["defect_free"] = true;
      AddDecoy(sample, base, idx);
      return sample;
    }
    Where where(base);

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
        const DefectContext ctx = Place(entry, prng, base, sample, where);
        const uint64_t sub = (static_cast<uint64_t>(e) << 32) | static_cast<uint64_t>(k);
        Rng rng = defect_rng.Fork(sub);
        DefectInstance inst = entry.model->Draw(ctx, rng);
        CheckInstance(inst, sample.image);
        FF_CHECK_MSG(entry.model->has_depth() || inst.depth_um.empty(),
                     "a defect type without depth drew one");
        const cv::Rect clip = inst.window & image_rect;
        if (clip.empty()) continue;
        const cv::Rect local_rect = clip - inst.window.tl();
        const cv::Mat local = inst.depth_um.empty() ? cv::Mat::zeros(clip.size(), CV_32FC1)
                                                    : inst.depth_um(local_rect);
        cv::Mat footprint = local > 0.0f;
        const bool has_depth = cv::countNonZero(footprint) > 0;
        if (!inst.albedo_gain.empty()) footprint |= inst.albedo_gain(local_rect) != 1.0f;
        if (!inst.coverage.empty()) footprint |= inst.coverage(local_rect) > 0.0f;
        if (cv::countNonZero(footprint) == 0) continue;
        cv::Mat mask = cv::Mat::zeros(size, CV_8UC1);
        footprint.copyTo(mask(clip));
        if (const TintOptions* tint = entry.model->tint()) {
          ApplyTint(sample.image, clip, local, pixel_size_um_, *tint, tint_rng.Fork(sub));
        }
        ApplyAlbedo(sample.image, clip, local_rect, inst);
        cv::Mat depth;  // the instance's depth over the image, if it has any
        if (has_depth) {
          depth = cv::Mat::zeros(size, CV_32FC1);
          local.copyTo(depth(clip));
          cv::Mat combined = sample.depth_um(clip);  // a view: max in place
          cv::max(combined, local, combined);
        }
        const int instance = static_cast<int>(sample.masks.size());
        sample.defects.push_back(dataset::MakeDefectRecord(instance, entry.type, mask, depth,
                                                           pixel_size_um_, std::move(inst.params)));
        sample.masks.push_back(std::move(mask));
      }
    }
    if (!sample.defects.empty() && has_depth_) {
      ShadeDefects(sample.image, sample.depth_um, pixel_size_um_, o_.shading);
    }
    sample.params["num_defects"] = sample.defects.size();
    return sample;
  }

 private:
  // Where a sample's instances may go, and the pixel lists its placement
  // fills on first need.
  struct Where {
    explicit Where(const photo::BaseImage& base) {
      // Surface defects go where the ROI and the part overlap (either may be absent).
      on_part = base.roi;
      const cv::Mat& fg = base.foreground;
      if (!fg.empty()) on_part = on_part.empty() ? fg : (on_part & fg);
    }
    cv::Mat on_part, surface_points, edge_points;
  };

  // The context of an instance of `entry` in `sample`, its centre drawn from
  // `rng` on the part's outline (edge types) or on the part.
  DefectContext Place(const DefectEntry& entry, Rng& rng, const photo::BaseImage& base,
                      const dataset::Sample& sample, Where& where) const {
    DefectContext ctx;
    ctx.pixel_size_um = pixel_size_um_;
    ctx.image_size = sample.image.size();
    ctx.image = &sample.image;
    ctx.foreground = base.foreground.empty() ? nullptr : &base.foreground;
    ctx.encoding = base.encoding;
    if (entry.model->placement() == Placement::kEdge) {
      ctx.center_px = PlaceOnEdge(rng, base, &where.edge_points, entry.type);
      ctx.outward = OutwardNormal(base.foreground, ctx.center_px);
    } else {
      ctx.center_px =
          PlaceCentre(rng, ctx.image_size, where.on_part, &where.surface_points, base, entry.type);
    }
    return ctx;
  }

  // A decoy on a defect-free sample, with probability decoy_fraction: from an
  // entry that draws them, by weight (equal shares without a type mix). Its
  // own stream, so a recipe without decoys draws what it drew before.
  void AddDecoy(dataset::Sample& sample, const photo::BaseImage& base, uint64_t idx) const {
    if (o_.decoy_fraction <= 0.0) return;
    Rng rng = Rng(seed_, idx, Stream::kPlacement).Fork(kDecoyFork);
    if (rng.Uniform() >= o_.decoy_fraction) return;
    double total = 0.0;
    for (const DefectEntry& entry : o_.defects) {
      if (entry.model->makes_decoys()) total += entry.weight >= 0 ? entry.weight : 1.0;
    }
    if (total <= 0.0) return;
    double u = rng.Uniform() * total;
    const DefectEntry* chosen = nullptr;
    for (const DefectEntry& entry : o_.defects) {
      if (!entry.model->makes_decoys()) continue;
      chosen = &entry;
      u -= entry.weight >= 0 ? entry.weight : 1.0;
      if (u < 0) break;
    }
    Where where(base);
    const DefectContext ctx = Place(*chosen, rng, base, sample, where);
    const cv::Size size = sample.image.size();
    Rng draw = rng.Fork(1);
    DefectInstance inst = chosen->model->DrawDecoy(ctx, draw);
    CheckInstance(inst, sample.image);
    const cv::Rect clip = inst.window & cv::Rect(0, 0, size.width, size.height);
    if (clip.empty()) return;
    ApplyAlbedo(sample.image, clip, clip - inst.window.tl(), inst);
    nlohmann::json params = std::move(inst.params);
    params["type"] = chosen->type;
    params["window"] = {inst.window.x, inst.window.y, inst.window.width, inst.window.height};
    sample.params["decoys"] = nlohmann::json::array({params});
  }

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

  // Fork of the placement stream that keys the defect-free sequence (beyond
  // the per-entry forks 0, 1, ...).
  static constexpr uint64_t kDefectFreeFork = 0xDEFEC7F4EEULL;
  // Fork of the placement stream for a defect-free sample's decoy.
  static constexpr uint64_t kDecoyFork = 0xDEC0FULL << 32;

  // Whether sample `idx` gets no defect: a Weyl sequence (golden ratio) with a
  // seeded offset, so any run of N samples holds the fraction within a few
  // samples, not ±√N as coin flips would, and each index decides alone.
  bool DefectFree(uint64_t idx) const {
    if (o_.defect_free_fraction <= 0.0) return false;
    constexpr double kGolden = 0.6180339887498949;
    const double u =
        std::fmod(defect_free_offset_ + static_cast<double>(idx % (1ULL << 40)) * kGolden, 1.0);
    return u < o_.defect_free_fraction;
  }

  static void CheckInstance(const DefectInstance& inst, const cv::Mat& image) {
    const cv::Size w = inst.window.size();
    FF_CHECK(inst.depth_um.empty() ||
             (inst.depth_um.type() == CV_32FC1 && inst.depth_um.size() == w));
    FF_CHECK(inst.albedo_gain.empty() ||
             (inst.albedo_gain.type() == CV_32FC1 && inst.albedo_gain.size() == w));
    FF_CHECK(inst.coverage.empty() ||
             (inst.coverage.type() == CV_32FC1 && inst.coverage.size() == w &&
              inst.replacement.type() == image.type() && inst.replacement.size() == w));
  }

  // A defect centre: uniform over the image, or over the part and the ROI when
  // there are masks (rejection first; a uniform pick among their pixels when
  // they are small).
  static cv::Point2d PlaceCentre(Rng& rng, cv::Size size, const cv::Mat& roi, cv::Mat* roi_points,
                                 const photo::BaseImage& base, const std::string& type) {
    if (roi.empty()) return {rng.Uniform(0, size.width), rng.Uniform(0, size.height)};
    for (int attempt = 0; attempt < 32; ++attempt) {
      const cv::Point2d p(rng.Uniform(0, size.width), rng.Uniform(0, size.height));
      if (roi.at<uint8_t>(static_cast<int>(p.y), static_cast<int>(p.x)) != 0) return p;
    }
    if (roi_points->empty()) cv::findNonZero(roi, *roi_points);
    if (roi_points->empty()) {
      throw Error(
          "no pixel of this image is both on the part and in the region of interest, so "
          "defect type '" +
              type + "' has nowhere to go",
          base.source, "check input.roi_mask and input.foreground for this image");
    }
    const auto i = static_cast<int>(rng.UniformInt(roi_points->total()));
    const cv::Point q = roi_points->at<cv::Point>(i);
    return {q.x + rng.Uniform(), q.y + rng.Uniform()};
  }

  // An edge defect centre: uniform over the part's outline (inside the ROI).
  static cv::Point2d PlaceOnEdge(Rng& rng, const photo::BaseImage& base, cv::Mat* edge_points,
                                 const std::string& type) {
    if (edge_points->empty()) {
      cv::Mat outline = Outline(base.foreground, base.linear.size());
      if (!base.roi.empty()) outline &= base.roi;
      cv::findNonZero(outline, *edge_points);
      if (edge_points->empty()) {
        throw Error(
            "the part's outline lies outside the region of interest, so edge defect type '" + type +
                "' has nowhere to go",
            base.source, "let input.roi_mask reach the part's edge (or the image border)");
      }
    }
    const auto i = static_cast<int>(rng.UniformInt(edge_points->total()));
    const cv::Point q = edge_points->at<cv::Point>(i);
    return {q.x + rng.Uniform(), q.y + rng.Uniform()};
  }

  SurfaceOptions o_;
  uint64_t seed_;
  std::shared_ptr<const photo::InputSource> input_;
  std::string name_;
  double pixel_size_um_ = 40.0;
  // Whether any defect type models depth: else the samples carry no depth map.
  bool has_depth_ = false;
  double defect_free_offset_ = 0.0;
};

std::unique_ptr<dataset::Generator> MakeSurfaceGeneratorFromRecipe(
    const recipe::Dict& section, const dataset::GeneratorContext& context,
    std::shared_ptr<const photo::InputSource> input) {
  return MakeSurfaceGenerator(ParseSurfaceOptions(section), context, std::move(input));
}

}  // namespace

std::unique_ptr<dataset::Generator> MakeSurfaceGenerator(
    SurfaceOptions options, const dataset::GeneratorContext& context,
    std::shared_ptr<const photo::InputSource> input, const std::string& name) {
  return std::make_unique<SurfaceGenerator>(std::move(options), context, std::move(input), name);
}

FF_REGISTER_PHOTO_GENERATOR("surface", MakeSurfaceGeneratorFromRecipe);

}  // namespace flawforge::surface
