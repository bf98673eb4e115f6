// Route-1 defect models: each draws one defect instance as a depth field and,
// optionally, an albedo gain and a replacement of the pixels (see
// DefectInstance).
//
// A defect model is built from one item of the recipe's `surface.defects` list
// and draws instances from a per-instance Rng. A new defect type is one file
// plus one registration line:
//
//   FF_REGISTER_DEFECT_MODEL("pit", MakePitModel);
#pragma once

#include <cstdint>
#include <functional>
#include <memory>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <optional>
#include <string>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/recipe/distribution.h"
#include "flawforge/util/registry.h"
#include "flawforge/util/rng.h"

namespace flawforge::surface {

// Depths below this (µm) are dropped, so a footprint ends where the defect
// stops being measurable instead of in a halo of numerical dust.
inline constexpr float kMinDepthUm = 0.05f;

// Where a type's instances are centred: anywhere on the part (the ROI and the
// foreground), or on the part's outline (the image border when the part fills
// the image).
enum class Placement { kSurface, kEdge };

// What a model needs to know to draw an instance.
struct DefectContext {
  // Centre of the instance in image pixels (x right, y down; pixel centres at +0.5).
  cv::Point2d center_px;
  // Physical size of one pixel, µm.
  double pixel_size_um = 40.0;
  // Size of the image the instance goes into.
  cv::Size image_size;
  // The sample's image before this instance (linear, CV_32FC1/3), or nullptr;
  // edge models read the background and the part's surface from it.
  const cv::Mat* image = nullptr;
  // Where the part is (CV_8UC1, 255 = part, image size), or nullptr when the
  // part fills the image; beyond the image border counts as background.
  const cv::Mat* foreground = nullptr;
  // Edge placement: unit vector from the part toward the background at
  // center_px (image axes, y down); (0, 0) for surface placement.
  cv::Point2d outward;
  // How the photo's file values were decoded to `image` (models that work on
  // the recorded values, as route 3's, encode back with it).
  image::ColorSpace encoding = image::ColorSpace::kSrgb;
};

// One drawn instance in a local window. The generator applies, in this order:
// the albedo gain, the replacement, then shades the depth. The instance mask
// is where any of the three is active (depth > 0, gain != 1, coverage > 0).
struct DefectInstance {
  // Window in image pixels; may extend past the image (the caller clips it).
  cv::Rect window;
  // Depth in µm (CV_32FC1, window size): >= 0, exactly 0 outside the footprint.
  cv::Mat depth_um;
  // Optional multiplicative albedo gain (CV_32FC1, window size; exactly 1
  // outside the footprint): stains, and the occlusion of a cavity. Empty = none.
  cv::Mat albedo_gain;
  // Optional coverage (CV_32FC1 in [0, 1], window size; exactly 0 outside the
  // footprint): the pixel becomes (1 - c) · pixel + c · replacement. Empty = none.
  cv::Mat coverage;
  // What covered pixels become (the image's type, window size): the background
  // for a chip, the part's surface for a burr. Set together with coverage.
  cv::Mat replacement;
  // The parameters drawn for this instance.
  nlohmann::json params = nlohmann::json::object();
};

// Colour and texture of corrosion products, blended into the albedo in
// proportion to depth (see shading.h).
struct TintOptions {
  // Colour of the corrosion product (linear B, G, R).
  std::vector<double> color_bgr = {0.05, 0.13, 0.30};
  // Blend weight at the deepest point of the instance (0 = no tint).
  double strength = 0.7;
  // Cell size of the blotchy texture of the deposit, mm.
  double noise_scale_mm = 0.4;
  // Relative strength of that texture (0 = uniform colour).
  double noise_amount = 0.6;
  void Check() const;
};

// Reads a `tint:` sub-dictionary (absent → nullopt).
std::optional<TintOptions> ParseTint(const recipe::Dict& dict, const std::string& key);

// A defect type: draws instances from its options.
class DefectModel {
 public:
  virtual ~DefectModel() = default;
  // Draws one instance at ctx.center_px. Const and thread-safe; a pure function
  // of (options, ctx, rng).
  virtual DefectInstance Draw(const DefectContext& ctx, Rng& rng) const = 0;
  // The corrosion-product tint of this type's instances, or nullptr for none.
  virtual const TintOptions* tint() const { return nullptr; }
  // Where this type's instances are centred.
  virtual Placement placement() const { return Placement::kSurface; }
  // Whether instances carry a depth (DefectInstance::depth_um). A recipe
  // whose types all answer no writes no depth map: its zeros would claim that
  // the defects are 0 µm deep, where their depth is unknown.
  virtual bool has_depth() const { return true; }
  // Whether the model draws decoys (DrawDecoy): models that move pixels
  // into the photo. A decoy is the model's cut and blend with nothing
  // defective inside (the photo's own surface from elsewhere); the generator
  // puts decoys on defect-free samples (surface.decoy_fraction), so that a
  // judge cannot take the seam of a moved defect for the defect.
  virtual bool makes_decoys() const { return false; }
  // Draws one decoy; only called when makes_decoys().
  virtual DefectInstance DrawDecoy(const DefectContext& ctx, Rng& rng) const;
};

// Builds a model from its recipe item; reads every key it uses and runs its
// options' Check() through dict.Checked().
using DefectFactory = std::function<std::unique_ptr<DefectModel>(const recipe::Dict& dict)>;

// Registers a defect type (from a static initialiser, via
// FF_REGISTER_DEFECT_MODEL; `where` is that line). A type registered twice is
// an error at first use (util/registry.h).
bool RegisterDefectModel(const std::string& type, DefectFactory factory,
                         const RegistrationSite& where = {});
// Names of the registered types, sorted.
std::vector<std::string> DefectModelNames();

// One entry of `surface.defects`: its type, how many instances a sample gets,
// and the model that draws them.
struct DefectEntry {
  // The type in the records: the item's `name`, else its `type`.
  std::string type;
  // Instances per sample (rounded, negative → 0).
  recipe::Distribution count = 1.0;
  // Share of the defective samples that get this entry, when the list is a
  // type mix (every entry has `weight`; each sample then takes exactly one
  // entry, drawn by weight, with at least one instance); < 0 = no mix.
  double weight = -1.0;
  std::shared_ptr<const DefectModel> model;
};

// Reads one `surface.defects[]` item: `type` (required, must be registered;
// otherwise an Error naming the nearest type), `count`, `weight`, `name` (the
// type its records carry; default `type`) and the model's keys.
DefectEntry ParseDefectEntry(const recipe::Dict& dict);

// Profile of a stamped stroke across its width, t = distance / half-width in [0, 1].
enum class CrossSection { kV, kU, kCrack };

// Relative depth of `section` at t in [0, 1] (1 at the centre line).
float CrossSectionDepth(CrossSection section, float t);

// Stamps a straight stroke from p0 to p1 (window pixels) into depth_um, keeping
// the maximum: depth and half-width are interpolated linearly along the stroke
// and shaped by `section` across it. Round caps join consecutive strokes.
void StampStroke(cv::Mat& depth_um, cv::Point2d p0, cv::Point2d p1, float depth0_um,
                 float depth1_um, float half_width0_px, float half_width1_px, CrossSection section);

// Sets depths below kMinDepthUm to exactly 0.
void DropShallow(cv::Mat& depth_um);

// A window of `half_extent_px` around `center` plus a margin, and the centre
// in window coordinates.
cv::Rect WindowAround(cv::Point2d center, double half_extent_x_px, double half_extent_y_px,
                      cv::Point2d* center_in_window);

// The part in `window` (CV_8UC1, 255 = part): ctx.foreground where the window
// lies in the image, background (0) beyond the image border; all part inside
// the image when ctx.foreground is nullptr.
cv::Mat PartInWindow(const DefectContext& ctx, const cv::Rect& window);

// What removing material may replace in `window`: the part grown by 2 px
// where a foreground mask bounds it, because the pixels on a photo's
// silhouette mix part and background and a threshold leaves some of them
// outside the mask (they would stay as a bright seam inside a chip).
cv::Mat RemovableInWindow(const DefectContext& ctx, const cv::Rect& window);

// A polygon around `center` (window pixels) with `vertices` corners at radius
// `half_along_px` along the unit direction `along` and `half_across_px` across
// it, each corner's radius scaled by 1 ± roughness and every side broken twice
// by midpoint displacement (a bitten, faceted outline), rasterised as area
// coverage in [0, 1] (CV_32FC1, `size`).
cv::Mat RoughPolygonCoverage(cv::Size size, cv::Point2d center, cv::Point2d along,
                             double half_along_px, double half_across_px, int vertices,
                             double roughness, Rng& rng);

// The faceted polygon of an edge defect (chip, burr) at ctx.center_px: its
// long axis (`half_along_px`) runs along the part's edge, turned by `tilt_deg`
// from the outward normal's perpendicular; `half_across_px` across it; edges
// softened by a Gaussian of `blur_px` (0 = none). Sets inst->window (with
// room for roughness and blur) and returns the coverage (CV_32FC1, window size).
cv::Mat EdgePolygonCoverage(const DefectContext& ctx, double half_along_px, double half_across_px,
                            double tilt_deg, int vertices, double roughness, double blur_px,
                            Rng& rng, DefectInstance* inst);

// What material removed at the part's edge shows (the image's type, window
// size): the mean and spread of the background pixels (ctx.foreground == 0)
// within `reach_px` of the window when there are enough of them, else
// `level` (linear) with a relative pixel noise of `noise`. `rng` keys the noise.
cv::Mat BackgroundFill(const DefectContext& ctx, const cv::Rect& window, double reach_px,
                       double level, double noise, Rng& rng);

// Sets coverage below 1/512 to exactly 0 (the footprint ends where a change
// would round away in an 8-bit image, not in a halo of dust).
void DropFaint(cv::Mat& coverage);

}  // namespace flawforge::surface

#define FF_REGISTER_DEFECT_MODEL_CONCAT2(a, b) a##b
#define FF_REGISTER_DEFECT_MODEL_CONCAT(a, b) FF_REGISTER_DEFECT_MODEL_CONCAT2(a, b)
#define FF_REGISTER_DEFECT_MODEL(type, factory)                                                   \
  [[maybe_unused]] static const bool FF_REGISTER_DEFECT_MODEL_CONCAT(ff_defect_model_registered_, \
                                                                     __LINE__) =                  \
      ::flawforge::surface::RegisterDefectModel(type, factory, FF_REGISTRATION_SITE)
