// Stamps: a user depth map (PNG/EXR) pressed into the surface.
#include <cmath>
#include <opencv2/core.hpp>

#include "flawforge/geometry/defects3d.h"
#include "flawforge/image/io.h"
#include "flawforge/util/error.h"

namespace flawforge::geometry {
namespace {

struct StampOptions {
  // Depth map file: linear values in [0, 1] (8/16-bit PNG, TIFF) or any float (EXR).
  std::string path;
  // Size of the map on the surface [width, height], mm.
  std::vector<double> size_mm = {2.0, 2.0};
  // Depth of a map value of 1, µm.
  recipe::Distribution depth_um = 50.0;
  // Rotation of the map's x axis in the tangent plane, degrees.
  recipe::Distribution orientation_deg = recipe::Distribution::Uniform(0.0, 360.0);

  void Check() const {
    FF_CHECK_OPTION(!path.empty(), "path", "give the depth map's file");
    FF_CHECK_OPTION(size_mm.size() == 2 && size_mm[0] > 0 && size_mm[1] > 0, "size_mm",
                    "give [width, height] in mm, both positive");
    recipe::CheckRange(depth_um, "depth_um", 0, false, 1e4, "use a depth in (0, 10000] µm");
  }
};

class StampShape : public DefectShape3d {
 public:
  StampShape(const LocalFrame& frame, std::shared_ptr<const cv::Mat> map, double w, double h,
             double depth_um)
      : frame_(frame), map_(std::move(map)), w_(w), h_(h), depth_um_(depth_um) {}

  double DepthUm(const Vec3d& p, const Vec3d& n) const override {
    const Vec3d l = frame_.ToLocal(p);
    if (!frame_.Faces(l, n, std::max(w_, h_))) return 0.0;
    // Image y runs down; the map's centre sits on the site.
    const double px = (l.x() / w_ + 0.5) * map_->cols - 0.5;
    const double py = (0.5 - l.y() / h_) * map_->rows - 0.5;
    if (px < -0.5 || py < -0.5 || px > map_->cols - 0.5 || py > map_->rows - 0.5) return 0.0;
    const int x0 = std::clamp(static_cast<int>(std::floor(px)), 0, map_->cols - 1);
    const int y0 = std::clamp(static_cast<int>(std::floor(py)), 0, map_->rows - 1);
    const int x1 = std::min(x0 + 1, map_->cols - 1), y1 = std::min(y0 + 1, map_->rows - 1);
    const double fx = std::clamp(px - x0, 0.0, 1.0), fy = std::clamp(py - y0, 0.0, 1.0);
    const auto at = [&](int y, int x) { return static_cast<double>(map_->at<float>(y, x)); };
    const double v = (1 - fy) * ((1 - fx) * at(y0, x0) + fx * at(y0, x1)) +
                     fy * ((1 - fx) * at(y1, x0) + fx * at(y1, x1));
    return std::max(0.0, v * depth_um_);
  }

 private:
  LocalFrame frame_;
  std::shared_ptr<const cv::Mat> map_;
  double w_, h_, depth_um_;
};

class StampModel : public Defect3dModel {
 public:
  StampModel(StampOptions o, std::shared_ptr<const cv::Mat> map)
      : o_(std::move(o)), map_(std::move(map)) {}
  std::unique_ptr<DefectShape3d> Draw(const DefectSite& site, Rng& rng) const override {
    const double depth_um = o_.depth_um.Sample(rng);
    const double orientation_deg = o_.orientation_deg.Sample(rng);
    const LocalFrame frame = site.frame.Rotated(orientation_deg * M_PI / 180.0);
    auto shape = std::make_unique<StampShape>(frame, map_, o_.size_mm[0], o_.size_mm[1], depth_um);
    shape->footprint.push_back({frame.origin, 0.5 * std::hypot(o_.size_mm[0], o_.size_mm[1])});
    shape->center = frame.origin;
    shape->params = {{"path", o_.path},
                     {"size_mm", o_.size_mm},
                     {"depth_um", depth_um},
                     {"orientation_deg", orientation_deg}};
    return shape;
  }

 private:
  StampOptions o_;
  std::shared_ptr<const cv::Mat> map_;
};

std::unique_ptr<Defect3dModel> MakeStampModel(const recipe::Dict& dict) {
  StampOptions o;
  o.path = dict.RequireString("path");
  o.size_mm = dict.GetDoubles("size_mm", o.size_mm);
  o.depth_um = dict.GetDist("depth_um", o.depth_um);
  o.orientation_deg = dict.GetDist("orientation_deg", o.orientation_deg);
  dict.Checked([&] { o.Check(); });
  cv::Mat img;
  try {
    img = image::ReadLinear(o.path, image::ColorSpace::kLinear);
  } catch (const Error& e) {
    throw e.WithWhere(dict.LocationOf("path"));
  }
  if (img.channels() == 3) {
    // Depth maps are grey; a colour file is averaged rather than refused.
    std::vector<cv::Mat> ch;
    cv::split(img, ch);
    img = (ch[0] + ch[1] + ch[2]) / 3.0;
  }
  return std::make_unique<StampModel>(std::move(o), std::make_shared<const cv::Mat>(img));
}

}  // namespace

FF_REGISTER_DEFECT3D_MODEL("stamp", MakeStampModel);

}  // namespace flawforge::geometry
