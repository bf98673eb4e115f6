// Exemplar defects: the user's own real defects, cut out along their masks and
// set into the good photos. A factory has a few real defect photos with masks;
// rather than painting something like them, this model moves them: each
// instance takes one real defect with the pixels around it, flips and scales
// it (a defect that crossed its photo from border to border is stretched to
// cross the new one), matches its brightness to the place it goes (the ratio of the surface
// around it there and in its own photo), and blends it in over a soft seam.
// A defect that touches its photo's border (a chip, a ragged edge of a part
// that fills the photo) is set against the same border of the new photo, so
// that what is missing at the edge stays at the edge.
//
// Albedo only (no depth): the pixels already hold the real light's shading.
#include <algorithm>
#include <cmath>
#include <filesystem>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/real_defects.h"
#include "flawforge/image/poisson.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"

namespace flawforge::surface {
namespace {

struct ExemplarOptions {
  // Real defect photos with masks: a folder or list as `fit-defects --real`
  // reads (dataset/real_defects.h), relative to the recipe's folder.
  std::string real;
  // Which of its types to take (the <type> folder names); empty = every type.
  std::vector<std::string> real_types;
  // Size factor of an instance (1 = as photographed). 1 by default: resampling
  // smooths the photo's grain and noise inside the defect, a cue a judge can
  // learn and that no real defect carries (docs/realism.md).
  recipe::Distribution scale = recipe::Distribution::Constant(1.0);
  // Mirror instances left-right and top-bottom at random (half of each).
  bool flip = true;
  // Width of the seam over which the exemplar blends into the photo, pixels.
  double feather_px = 2.0;
  // Pixels of the exemplar's own photo kept around its mask (context that
  // blends across the seam), pixels.
  int margin_px = 4;
  // How the exemplar meets the photo: "alpha" (a soft seam of feather_px
  // where exemplar and photo mix) or "poisson" (seamless cloning,
  // image/poisson.h: the exemplar's gradients over its mask and feather_px of
  // its own surroundings, meeting the photo without a step).
  std::string blend = "alpha";
  // Brightness matching: "ratio" (scale by the ratio of the surrounding
  // surface here and in its photo) or "none".
  std::string match = "ratio";
  // A mask within this many pixels of its photo's border makes an edge
  // exemplar (set against the same border).
  int border_px = 2;

  void Check() const {
    recipe::CheckRange(scale, "scale", 0.05, true, 20, "use a size factor, e.g. [0.85, 1.2]");
    FF_CHECK_OPTION(feather_px >= 0 && feather_px <= 50, "feather_px", "use 0..50 pixels");
    FF_CHECK_OPTION(margin_px >= 0 && margin_px <= 100, "margin_px", "use 0..100 pixels");
    FF_CHECK_OPTION(match == "ratio" || match == "none", "match", "use ratio or none");
    FF_CHECK_OPTION(blend == "alpha" || blend == "poisson", "blend", "use alpha or poisson");
    FF_CHECK_OPTION(border_px >= 0 && border_px <= 50, "border_px", "use 0..50 pixels");
  }
};

// One real defect, cut out: its pixels (linear grey or BGR) and mask around
// the mask's bounding box plus a margin, which borders of its photo it
// touches, and the mean of the surface just around it.
struct Exemplar {
  std::string name;
  cv::Mat pixels;  // CV_32FC1 or CV_32FC3
  cv::Mat mask;    // CV_8UC1 0/255
  bool left = false, right = false, top = false, bottom = false;
  double ring_mean = 0.0;
};

// Mean (over channels) of `image` where `where` is set; `fallback` when it is nowhere.
double MeanWhere(const cv::Mat& image, const cv::Mat& where, double fallback) {
  if (cv::countNonZero(where) == 0) return fallback;
  const cv::Scalar m = cv::mean(image, where);
  double sum = 0.0;
  for (int c = 0; c < image.channels(); ++c) sum += m[c];
  return sum / image.channels();
}

// The ring of `mask` grown by `reach` pixels, minus the mask (CV_8UC1).
cv::Mat Ring(const cv::Mat& mask, int reach) {
  cv::Mat grown;
  const cv::Mat k =
      cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * reach + 1, 2 * reach + 1));
  cv::dilate(mask, grown, k);
  return grown & ~mask;
}

Exemplar CutOut(const dataset::RealDefect& d, const ExemplarOptions& o) {
  const dataset::RealDefectPixels px = dataset::LoadRealDefect(d);
  cv::Rect box = cv::boundingRect(px.mask);
  const cv::Rect whole(0, 0, px.mask.cols, px.mask.rows);
  Exemplar e;
  e.name = std::filesystem::path(d.image_path).filename().string();
  e.left = box.x <= o.border_px;
  e.top = box.y <= o.border_px;
  e.right = box.x + box.width >= whole.width - o.border_px;
  e.bottom = box.y + box.height >= whole.height - o.border_px;
  box = cv::Rect(box.x - o.margin_px, box.y - o.margin_px, box.width + 2 * o.margin_px,
                 box.height + 2 * o.margin_px) &
        whole;
  // An edge exemplar runs to its photo's border on the touching side.
  if (e.left) box = cv::Rect(0, box.y, box.x + box.width, box.height);
  if (e.top) box = cv::Rect(box.x, 0, box.width, box.y + box.height);
  if (e.right) box.width = whole.width - box.x;
  if (e.bottom) box.height = whole.height - box.y;
  e.pixels = px.linear(box).clone();
  e.mask = px.mask(box).clone();
  const cv::Mat ring = Ring(px.mask, 6);
  e.ring_mean = MeanWhere(px.linear, ring, MeanWhere(px.linear, ~px.mask, 0.5));
  return e;
}

// The pixels of `image` in `rect`, which may reach past the image: the parts
// outside are the image mirrored at its border.
cv::Mat CropReflected(const cv::Mat& image, const cv::Rect& rect) {
  const cv::Rect whole(0, 0, image.cols, image.rows);
  const cv::Rect inside = rect & whole;
  if (inside == rect) return image(rect).clone();
  cv::Mat out;
  if (inside.empty()) {
    // Entirely outside (a window larger than this photo, placed against a
    // far border): the photo resized to the window, still its own surface.
    cv::resize(image, out, rect.size(), 0, 0, cv::INTER_LINEAR);
    return out;
  }
  const int left = inside.x - rect.x, top = inside.y - rect.y;
  const int right = rect.br().x - inside.br().x, bottom = rect.br().y - inside.br().y;
  cv::copyMakeBorder(image(inside), out, top, bottom, left, right, cv::BORDER_REFLECT_101);
  return out;
}

class ExemplarModel : public DefectModel {
 public:
  ExemplarModel(ExemplarOptions options, std::vector<Exemplar> exemplars)
      : o_(std::move(options)), exemplars_(std::move(exemplars)) {}

  DefectInstance Draw(const DefectContext& ctx, Rng& rng) const override {
    const Placed p = Place(ctx, rng);
    return Blend(ctx, p, p.pixels, p.ex->ring_mean);
  }

  // A decoy: an exemplar's mask, flips and seam with the photo's own surface
  // from another place inside, so that a judge sees seams on good images too.
  bool makes_decoys() const override { return true; }
  bool has_depth() const override { return false; }
  DefectInstance DrawDecoy(const DefectContext& ctx, Rng& rng) const override {
    FF_CHECK_MSG(ctx.image != nullptr, "an exemplar decoy needs the photo");
    const Placed p = Place(ctx, rng);
    const cv::Size img = ctx.image_size;
    const cv::Size w = p.window.size();
    // Where the surface comes from: anywhere the window fits, but at the same
    // border for an edge exemplar (the outline looks like itself there).
    cv::Point from(static_cast<int>(
                       rng.UniformInt(static_cast<uint64_t>(std::max(1, img.width - w.width + 1)))),
                   static_cast<int>(rng.UniformInt(
                       static_cast<uint64_t>(std::max(1, img.height - w.height + 1)))));
    if (p.left || p.right) from.x = p.window.x;
    if (p.top || p.bottom) from.y = p.window.y;
    cv::Mat content = CropReflected(*ctx.image, cv::Rect(from, w));
    if (p.hflip) cv::flip(content, content, 1);
    if (p.vflip) cv::flip(content, content, 0);
    if (from == p.window.tl() && !p.hflip && !p.vflip) cv::flip(content, content, -1);
    DefectInstance inst = Blend(ctx, p, content, MeanWhere(content, ~p.mask, 0.5));
    inst.params["from"] = {from.x, from.y};
    return inst;
  }

 private:
  // An exemplar drawn and set into the new photo: its pixels and mask after
  // the flips, scaling and stretching, and where they go.
  struct Placed {
    const Exemplar* ex = nullptr;
    cv::Mat pixels, mask;
    cv::Rect window;
    double scale = 1.0;
    bool hflip = false, vflip = false;
    bool left = false, right = false, top = false, bottom = false;
    bool span = false;
  };

  Placed Place(const DefectContext& ctx, Rng& rng) const {
    Placed p;
    const size_t pick = rng.UniformInt(exemplars_.size());
    p.ex = &exemplars_[pick];
    const Exemplar& ex = *p.ex;
    p.scale = o_.scale.Sample(rng);
    const uint32_t bits = rng.NextU32();
    p.hflip = o_.flip && (bits & 1u) != 0;
    p.vflip = o_.flip && (bits & 2u) != 0;
    const double along = rng.Uniform();

    cv::Mat pixels = ex.pixels, mask = ex.mask;
    if (p.scale != 1.0) {
      const cv::Size size(std::max(1, static_cast<int>(std::lround(pixels.cols * p.scale))),
                          std::max(1, static_cast<int>(std::lround(pixels.rows * p.scale))));
      cv::resize(ex.pixels, pixels, size, 0, 0, p.scale < 1.0 ? cv::INTER_AREA : cv::INTER_LINEAR);
      cv::resize(ex.mask, mask, size, 0, 0, cv::INTER_LINEAR);
      mask = mask > 127;
    }
    bool left = ex.left, right = ex.right, top = ex.top, bottom = ex.bottom;
    // Flipped into new buffers: at scale 1 `pixels` and `mask` still share
    // the exemplar's, which every draw (on every thread) reads.
    auto flip = [](cv::Mat& m, int axis) {
      cv::Mat flipped;
      cv::flip(m, flipped, axis);
      m = flipped;
    };
    if (p.hflip) {
      flip(pixels, 1);
      flip(mask, 1);
      std::swap(left, right);
    }
    if (p.vflip) {
      flip(pixels, 0);
      flip(mask, 0);
      std::swap(top, bottom);
    }

    // An exemplar that ran from border to border of its photo (a band across
    // the part) spans this photo the same way: stretched along that axis to
    // its side, so that no seam of the band ends inside the part.
    const cv::Size img = ctx.image_size;
    const bool span_x = left && right && pixels.cols != img.width;
    const bool span_y = top && bottom && pixels.rows != img.height;
    if (span_x || span_y) {
      // The size changes, so resize writes new buffers, not the shared ones.
      const cv::Size size(span_x ? img.width : pixels.cols, span_y ? img.height : pixels.rows);
      cv::resize(pixels, pixels, size, 0, 0, cv::INTER_LINEAR);
      cv::resize(mask, mask, size, 0, 0, cv::INTER_LINEAR);
      mask = mask > 127;
    }

    // Where it goes: centred on ctx.center_px, or against the borders it touched.
    cv::Point tl(static_cast<int>(std::lround(ctx.center_px.x - 0.5 * pixels.cols)),
                 static_cast<int>(std::lround(ctx.center_px.y - 0.5 * pixels.rows)));
    const bool edge_x = left || right, edge_y = top || bottom;
    if (edge_x || edge_y) {
      // Along a border the position is free: drawn here, not from the centre,
      // so that an edge exemplar is placed like the others along its border.
      if (edge_x && !edge_y) {
        tl.y = static_cast<int>(std::lround(along * std::max(0, img.height - pixels.rows)));
      }
      if (edge_y && !edge_x) {
        tl.x = static_cast<int>(std::lround(along * std::max(0, img.width - pixels.cols)));
      }
      if (left) tl.x = 0;
      if (right) tl.x = img.width - pixels.cols;
      if (top) tl.y = 0;
      if (bottom) tl.y = img.height - pixels.rows;
    }
    p.pixels = pixels;
    p.mask = mask;
    p.window = cv::Rect(tl, pixels.size());
    p.left = left;
    p.right = right;
    p.top = top;
    p.bottom = bottom;
    p.span = span_x || span_y;
    return p;
  }

  // `content` (the window's size) blended into the photo along the placed
  // mask; `content_around` is the mean of the surface around the mask in the
  // photo the content comes from.
  DefectInstance Blend(const DefectContext& ctx, const Placed& p, const cv::Mat& content,
                       double content_around) const {
    const cv::Size img = ctx.image_size;
    DefectInstance inst;
    inst.window = p.window;
    const bool poisson = o_.blend == "poisson" && ctx.image != nullptr;
    const int reach = static_cast<int>(std::ceil(o_.feather_px));
    cv::Mat cover;
    if (poisson) {
      // Poisson: the mask and a seam of the exemplar's own surroundings are
      // solved (below); the coverage is 1 over them.
      cv::Mat region = p.mask;
      if (reach > 0) {
        cv::dilate(
            p.mask, region,
            cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * reach + 1, 2 * reach + 1)));
      }
      region.convertTo(cover, CV_32F, 1.0 / 255.0);
    } else {
      // Coverage: 1 on the mask, falling to 0 over the seam outside it.
      p.mask.convertTo(cover, CV_32F, 1.0 / 255.0);
      if (o_.feather_px > 0) {
        cv::Mat dist;
        cv::distanceTransform(~p.mask, dist, cv::DIST_L2, 3);
        cv::Mat seam = 1.0 - dist / static_cast<float>(o_.feather_px + 1.0);
        seam = cv::max(seam, 0.0);
        seam.setTo(0.0f, dist > static_cast<float>(reach));
        cover = cv::max(cover, seam);
      }
      DropFaint(cover);
    }

    // Brightness: the surface around the window here against around the content there.
    double gain = 1.0;
    const cv::Rect inside = inst.window & cv::Rect(cv::Point(0, 0), img);
    if (o_.match == "ratio" && ctx.image != nullptr && content_around > 1e-4) {
      if (!inside.empty()) {
        const cv::Mat here = (*ctx.image)(inside);
        const cv::Mat covered = cover(inside - inst.window.tl()) > 0.0f;
        const double around = MeanWhere(here, ~covered, MeanWhere(here, covered, content_around));
        gain = std::clamp(around / content_around, 0.5, 2.0);
      }
    }
    cv::Mat replacement;
    content.convertTo(replacement, content.type(), gain);
    replacement = cv::min(cv::max(replacement, 0.0), 1.0);
    if (ctx.image != nullptr && replacement.channels() != ctx.image->channels()) {
      cv::cvtColor(replacement, replacement,
                   replacement.channels() == 1 ? cv::COLOR_GRAY2BGR : cv::COLOR_BGR2GRAY);
    }
    if (ctx.image != nullptr && replacement.type() != ctx.image->type()) {
      replacement.convertTo(replacement, ctx.image->type());
    }
    if (poisson && !inside.empty()) {
      // Solved over the part of the window inside the photo. The region keeps
      // one pixel off the window's sides inside the photo, so that each of its
      // pixels has its neighbours in the window; at the photo's border it is free.
      const cv::Rect local = inside - inst.window.tl();
      cv::Mat region = cover(local) > 0.0f;
      if (inside.x > 0) region.col(0).setTo(0);
      if (inside.y > 0) region.row(0).setTo(0);
      if (inside.br().x < img.width) region.col(region.cols - 1).setTo(0);
      if (inside.br().y < img.height) region.row(region.rows - 1).setTo(0);
      cv::Mat cloned = image::PoissonClone(replacement(local), (*ctx.image)(inside), region);
      cloned = cv::min(cv::max(cloned, 0.0), 1.0);
      cloned.copyTo(replacement(local));
      cover.setTo(0.0f);
      region.convertTo(cover(local), CV_32F, 1.0 / 255.0);
    }
    inst.coverage = cover;
    inst.replacement = replacement;
    inst.params = {{"exemplar", p.ex->name}, {"scale", p.scale},
                   {"hflip", p.hflip},       {"vflip", p.vflip},
                   {"gain", gain},           {"edge", p.left || p.right || p.top || p.bottom},
                   {"span", p.span}};
    if (poisson) inst.params["blend"] = "poisson";
    return inst;
  }

  ExemplarOptions o_;
  std::vector<Exemplar> exemplars_;
};

std::unique_ptr<DefectModel> MakeExemplarModel(const recipe::Dict& dict) {
  ExemplarOptions o;
  o.real = dict.RequireString("real");
  o.real_types = dict.GetStrings("real_types", o.real_types);
  o.scale = dict.GetDist("scale", o.scale);
  o.flip = dict.GetBool("flip", o.flip);
  o.feather_px = dict.GetDouble("feather_px", o.feather_px);
  o.margin_px = static_cast<int>(dict.GetInt("margin_px", o.margin_px));
  o.match = dict.GetString("match", o.match);
  o.blend = dict.GetString("blend", o.blend);
  o.border_px = static_cast<int>(dict.GetInt("border_px", o.border_px));
  dict.Checked([&] { o.Check(); });
  // Relative to the recipe's folder, as the recipe's other paths (a recipe
  // given as text is named BASE_DIR/<recipe text>, so it resolves against
  // BASE_DIR; a bare name, as in tests, against the working folder).
  std::filesystem::path path(o.real);
  const std::filesystem::path recipe_dir = std::filesystem::path(dict.file()).parent_path();
  if (path.is_relative() && !recipe_dir.empty()) path = recipe_dir / path;
  dataset::RealDefectSet set;
  try {
    set = dataset::ReadRealDefects(path.lexically_normal().string());
  } catch (const Error& e) {
    dict.Fail("real", e.what_text() + " (" + e.where() + ")", e.fix());
  }
  std::vector<Exemplar> exemplars;
  for (const std::string& t : o.real_types) {
    if (std::find(set.types.begin(), set.types.end(), t) == set.types.end()) {
      std::string have;
      for (const auto& s : set.types) have += (have.empty() ? "" : ", ") + s;
      dict.Fail("real_types", "no real defects of type '" + t + "' in " + o.real,
                "use the names of its type folders: " + have);
    }
  }
  for (const dataset::RealDefect& d : set.items) {
    if (!o.real_types.empty() &&
        std::find(o.real_types.begin(), o.real_types.end(), d.type) == o.real_types.end()) {
      continue;
    }
    exemplars.push_back(CutOut(d, o));
  }
  if (exemplars.empty()) {
    dict.Fail("real", "no real defect with a mask in " + o.real,
              "give a folder of <type>/NAME.jpg with NAME.png masks (or a list of them)");
  }
  return std::make_unique<ExemplarModel>(std::move(o), std::move(exemplars));
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("exemplar", MakeExemplarModel);

}  // namespace flawforge::surface
