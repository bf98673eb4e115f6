#include "flawforge/routes/generative/diffusion_defect.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <mutex>
#include <opencv2/imgproc.hpp>

#include "flawforge/image/io.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::generative {
namespace fs = std::filesystem;

void DiffusionDefectOptions::Check() const {
  FF_CHECK_OPTION(masks == "training" || masks == "route1", "masks", "use training or route1");
  warp.Check();
  FF_CHECK_OPTION(sampler.steps >= 1 && sampler.steps <= 1000, "steps", "use 1..1000 steps");
  FF_CHECK_OPTION(sampler.eta >= 0 && sampler.eta <= 1, "eta", "use 0 (DDIM) .. 1 (DDPM-like)");
  FF_CHECK_OPTION(candidates >= 1 && candidates <= 64, "candidates", "use 1..64");
  FF_CHECK_OPTION(context_px >= 0 && context_px <= 256, "context_px", "use 0..256 pixels");
}

DiffusionDefectOptions ParseDiffusionDefectOptions(const recipe::Dict& dict,
                                                   DiffusionDefectOptions o) {
  o.masks = dict.GetEnum("masks", o.masks, {"training", "route1"});
  o.warp.flip = dict.GetBool("flip", o.warp.flip);
  o.warp.rotate_deg = dict.GetDist("rotate_deg", o.warp.rotate_deg);
  o.warp.scale = dict.GetDist("scale", o.warp.scale);
  o.warp.elastic_px = dict.GetDouble("elastic_px", o.warp.elastic_px);
  o.warp.elastic_cell_px = dict.GetDouble("elastic_cell_px", o.warp.elastic_cell_px);
  o.sampler.steps = static_cast<int>(dict.GetInt("steps", o.sampler.steps));
  o.sampler.eta = dict.GetDouble("eta", o.sampler.eta);
  o.candidates = static_cast<int>(dict.GetInt("candidates", o.candidates));
  o.context_px = static_cast<int>(dict.GetInt("context_px", o.context_px));
  dict.Checked([&] { o.Check(); });
  return o;
}

std::string RecipePath(const recipe::Dict& dict, const std::string& path) {
  // As exemplar.cc: against the recipe's folder, which a recipe given as
  // text names by its base folder.
  fs::path p(path);
  const fs::path recipe_dir = fs::path(dict.file()).parent_path();
  if (p.is_relative() && !recipe_dir.empty()) p = recipe_dir / p;
  return p.lexically_normal().string();
}

std::shared_ptr<const learn::DiffusionModel> LoadDiffusionModel(const std::string& path) {
  static std::mutex mu;
  static std::map<std::string, std::weak_ptr<const learn::DiffusionModel>> cache;
  std::error_code ec;
  const std::string key = fs::weakly_canonical(path, ec).string();
  const std::lock_guard<std::mutex> lock(mu);
  if (auto model = cache[key].lock()) return model;
  auto model = learn::DiffusionModel::Load(path);
  cache[key] = model;
  return model;
}

namespace {

// Code values (what the model was trained on) of a linear window, and back.
cv::Mat ToCode(const cv::Mat& linear, image::ColorSpace encoding) {
  cv::Mat out = linear.clone();
  if (encoding == image::ColorSpace::kSrgb) {
    out.forEach<float>([](float& v, const int*) { v = image::LinearToSrgb(v); });
  }
  return out;
}
cv::Mat FromCode(const cv::Mat& code, image::ColorSpace encoding) {
  cv::Mat out = code.clone();
  if (encoding == image::ColorSpace::kSrgb) {
    out.forEach<float>([](float& v, const int*) { v = image::SrgbToLinear(v); });
  }
  return out;
}

// A mask placed in the photo: CV_8UC1 0/255 over `window` (image pixels;
// may reach past the image).
struct PlacedMask {
  cv::Mat mask;
  cv::Rect window;
  nlohmann::json params = nlohmann::json::object();
};

class DiffusionDefect : public surface::DefectModel {
 public:
  DiffusionDefect(DiffusionDefectOptions o, std::shared_ptr<const learn::DiffusionModel> model,
                  int type, std::vector<const learn::TrainingMask*> masks,
                  std::shared_ptr<const surface::DefectModel> shape)
      : o_(std::move(o)),
        model_(std::move(model)),
        type_(type),
        masks_(std::move(masks)),
        shape_(std::move(shape)) {
    if (shape_) {
      placement_ = shape_->placement();
    } else {
      const auto edge = std::count_if(masks_.begin(), masks_.end(), [](const auto* m) {
        return m->left || m->right || m->top || m->bottom;
      });
      placement_ = 2 * edge > static_cast<int64_t>(masks_.size()) ? surface::Placement::kEdge
                                                                  : surface::Placement::kSurface;
    }
  }

  surface::Placement placement() const override { return placement_; }
  bool has_depth() const override { return false; }

  surface::DefectInstance Draw(const surface::DefectContext& ctx, Rng& rng) const override {
    FF_CHECK_MSG(ctx.image != nullptr, "a diffusion defect needs the photo");
    if (ctx.image->channels() != model_->channels()) {
      throw Error(std::string("the generator model was trained on ") +
                      (model_->channels() == 1 ? "grey" : "colour") + " photos, this photo is " +
                      (ctx.image->channels() == 1 ? "grey" : "colour"),
                  model_->dir(), "train the model on photos like these (train-generator --good)");
    }
    PlacedMask placed = shape_ ? FromShape(ctx, rng) : FromTraining(ctx, rng);
    const cv::Rect image_rect(cv::Point(0, 0), ctx.image_size);
    // Grown as the training masks were, and cut to the photo.
    if (model_->grow_px() > 0) {
      const int g = model_->grow_px();
      cv::Mat grown;
      cv::copyMakeBorder(placed.mask, grown, g, g, g, g, cv::BORDER_CONSTANT, cv::Scalar(0));
      cv::dilate(grown, grown,
                 cv::getStructuringElement(cv::MORPH_ELLIPSE, cv::Size(2 * g + 1, 2 * g + 1)));
      placed.mask = grown;
      placed.window = cv::Rect(placed.window.x - g, placed.window.y - g,
                               placed.window.width + 2 * g, placed.window.height + 2 * g);
    }
    const cv::Rect in_image = placed.window & image_rect;
    cv::Mat mask_in = cv::Mat::zeros(ctx.image_size, CV_8UC1);
    if (!in_image.empty()) placed.mask(in_image - placed.window.tl()).copyTo(mask_in(in_image));
    const cv::Rect box = cv::boundingRect(mask_in);
    surface::DefectInstance inst;
    if (box.empty()) {
      inst.window = cv::Rect(0, 0, 1, 1);
      inst.coverage = cv::Mat::zeros(1, 1, CV_32FC1);
      inst.replacement = cv::Mat::zeros(1, 1, ctx.image->type());
      return inst;
    }
    // The model's window: the mask with context around it, at least the
    // training crop, inside the photo where it fits.
    const int side_x = std::max(model_->crop(), box.width + 2 * o_.context_px);
    const int side_y = std::max(model_->crop(), box.height + 2 * o_.context_px);
    auto start = [](int centre_lo, int extent, int side, int image_extent) {
      if (side >= image_extent) return 0;
      const int s = centre_lo + extent / 2 - side / 2;
      return std::clamp(s, 0, image_extent - side);
    };
    const cv::Rect window(start(box.x, box.width, side_x, ctx.image_size.width),
                          start(box.y, box.height, side_y, ctx.image_size.height),
                          std::min(side_x, ctx.image_size.width),
                          std::min(side_y, ctx.image_size.height));
    const cv::Mat mask = mask_in(window).clone();
    const cv::Mat code = ToCode((*ctx.image)(window), ctx.encoding);

    std::vector<double> scores;
    cv::Mat best;
    double best_score = -1.0;
    for (int c = 0; c < o_.candidates; ++c) {
      const Rng noise = rng.Fork(static_cast<uint64_t>(c) + 1);
      cv::Mat candidate = model_->Inpaint(code, mask, type_, o_.sampler, noise);
      const double score = model_->Score(candidate, mask, type_);
      scores.push_back(score);
      if (score > best_score) {
        best_score = score;
        best = candidate;
      }
    }
    inst.window = window;
    mask.convertTo(inst.coverage, CV_32F, 1.0 / 255.0);
    inst.replacement = FromCode(best, ctx.encoding);
    inst.params = std::move(placed.params);
    inst.params["model"] = model_->hash();
    inst.params["model_type"] = model_->types()[static_cast<size_t>(type_)];
    inst.params["steps"] = o_.sampler.steps;
    inst.params["candidate_scores"] = scores;
    inst.params["critic_score"] = best_score;
    return inst;
  }

 private:
  // A training mask of the type, warped, at ctx.center_px or against the
  // borders it touched (stretched across a photo it spanned).
  PlacedMask FromTraining(const surface::DefectContext& ctx, Rng& rng) const {
    const size_t pick = rng.UniformInt(masks_.size());
    const learn::TrainingMask& m = *masks_[pick];
    learn::WarpedMask w = learn::WarpMask(m, o_.warp, rng);
    const cv::Size img = ctx.image_size;
    const bool span_x = w.left && w.right && w.mask.cols != img.width;
    const bool span_y = w.top && w.bottom && w.mask.rows != img.height;
    if (span_x || span_y) {
      cv::Mat stretched;
      cv::resize(w.mask, stretched,
                 cv::Size(span_x ? img.width : w.mask.cols, span_y ? img.height : w.mask.rows), 0,
                 0, cv::INTER_LINEAR);
      w.mask = stretched > 127;
    }
    cv::Point tl(static_cast<int>(std::lround(ctx.center_px.x - 0.5 * w.mask.cols)),
                 static_cast<int>(std::lround(ctx.center_px.y - 0.5 * w.mask.rows)));
    const bool edge = w.left || w.right || w.top || w.bottom;
    if (edge && ctx.foreground == nullptr) {
      // The part fills the photo: against the same borders, free along them.
      const double along = rng.Uniform();
      const bool ex = w.left || w.right, ey = w.top || w.bottom;
      if (ex && !ey)
        tl.y = static_cast<int>(std::lround(along * std::max(0, img.height - w.mask.rows)));
      if (ey && !ex)
        tl.x = static_cast<int>(std::lround(along * std::max(0, img.width - w.mask.cols)));
      if (w.left) tl.x = 0;
      if (w.right) tl.x = img.width - w.mask.cols;
      if (w.top) tl.y = 0;
      if (w.bottom) tl.y = img.height - w.mask.rows;
    }
    PlacedMask p;
    p.mask = w.mask;
    p.window = cv::Rect(tl, w.mask.size());
    p.params = {
        {"masks", "training"}, {"mask_from", m.source}, {"edge", edge}, {"span", span_x || span_y}};
    return p;
  }

  // The footprint of a route-1 defect drawn at ctx.center_px.
  PlacedMask FromShape(const surface::DefectContext& ctx, Rng& rng) const {
    surface::DefectInstance s = shape_->Draw(ctx, rng);
    cv::Mat footprint = cv::Mat::zeros(s.window.size(), CV_8UC1);
    if (!s.depth_um.empty()) footprint |= s.depth_um > 0.0f;
    if (!s.albedo_gain.empty()) footprint |= s.albedo_gain != 1.0f;
    if (!s.coverage.empty()) footprint |= s.coverage > 0.0f;
    PlacedMask p;
    p.mask = footprint;
    p.window = s.window;
    p.params = {{"masks", "route1"}, {"shape", std::move(s.params)}};
    return p;
  }

  DiffusionDefectOptions o_;
  std::shared_ptr<const learn::DiffusionModel> model_;
  int type_ = 0;
  std::vector<const learn::TrainingMask*> masks_;
  std::shared_ptr<const surface::DefectModel> shape_;
  surface::Placement placement_ = surface::Placement::kSurface;
};

}  // namespace

std::unique_ptr<surface::DefectModel> MakeDiffusionDefect(
    const DiffusionDefectOptions& o, std::shared_ptr<const learn::DiffusionModel> model,
    std::shared_ptr<const surface::DefectModel> shape, const recipe::Dict& dict,
    const std::string& type_key) {
  const int type = model->TypeIndex(o.model_type);
  if (type < 0) {
    std::string have;
    for (const auto& t : model->types()) have += (have.empty() ? "" : ", ") + t;
    dict.Fail(type_key, "the model in " + o.model + " did not learn type '" + o.model_type + "'",
              "use one of its types: " + have);
  }
  std::vector<const learn::TrainingMask*> masks;
  for (const auto& m : model->training_masks()) {
    if (m.type == o.model_type) masks.push_back(&m);
  }
  if (o.masks == "training" && masks.empty()) {
    dict.Fail("masks", "the model holds no training masks of type '" + o.model_type + "'",
              "use masks: route1 with a shape, or train the model again");
  }
  if (o.masks == "route1" && !shape) {
    dict.Fail("shape", "masks: route1 needs a route-1 defect to take the shape of",
              "add shape: {type: crack, ...} (any surface.defects item)");
  }
  return std::make_unique<DiffusionDefect>(o, std::move(model), type, std::move(masks),
                                           std::move(shape));
}

namespace {

// `type: diffusion` in a route-1 recipe: model, model_type and the keys above.
std::unique_ptr<surface::DefectModel> MakeDiffusionItem(const recipe::Dict& dict) {
  DiffusionDefectOptions o;
  o.model = RecipePath(dict, dict.RequireString("model"));
  o.model_type = dict.RequireString("model_type");
  o = ParseDiffusionDefectOptions(dict, o);
  std::shared_ptr<const surface::DefectModel> shape;
  if (o.masks == "route1" && dict.Has("shape")) {
    shape = surface::ParseDefectEntry(dict.Child("shape")).model;
  }
  std::shared_ptr<const learn::DiffusionModel> model;
  try {
    model = LoadDiffusionModel(o.model);
  } catch (const Error& e) {
    dict.Fail("model", e.what_text() + " (" + e.where() + ")", e.fix());
  }
  return MakeDiffusionDefect(o, model, shape, dict, "model_type");
}

}  // namespace

FF_REGISTER_DEFECT_MODEL("diffusion", MakeDiffusionItem);

}  // namespace flawforge::generative
