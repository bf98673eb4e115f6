#include "flawforge/render/camera.h"

#include <cmath>
#include <string>

#include "flawforge/util/error.h"

namespace flawforge::render {
namespace {

bool AllFinite(const std::vector<double>& v) {
  for (double x : v) {
    if (!std::isfinite(x)) return false;
  }
  return true;
}

Eigen::Vector3d ToVec3(const std::vector<double>& v) { return {v[0], v[1], v[2]}; }

}  // namespace

void CameraOptions::Check() const {
  FF_CHECK_OPTION(type == "pinhole" || type == "orthographic", "type",
                  "use type: pinhole or type: orthographic");
  FF_CHECK_OPTION(width_px > 0 && width_px <= 65536, "width_px",
                  "give an image width between 1 and 65536 pixels");
  FF_CHECK_OPTION(height_px > 0 && height_px <= 65536, "height_px",
                  "give an image height between 1 and 65536 pixels");
  // Every number must be finite: NaN passes every comparison below silently.
  const std::pair<const char*, double> numbers[] = {{"focal_length_mm", focal_length_mm},
                                                    {"sensor_width_mm", sensor_width_mm},
                                                    {"sensor_height_mm", sensor_height_mm},
                                                    {"fx_px", fx_px},
                                                    {"fy_px", fy_px},
                                                    {"k1", k1},
                                                    {"k2", k2},
                                                    {"k3", k3},
                                                    {"p1", p1},
                                                    {"p2", p2},
                                                    {"field_of_view_mm", field_of_view_mm},
                                                    {"magnification", magnification},
                                                    {"pixel_size_um", pixel_size_um},
                                                    {"cx_px", cx_px.value_or(0.0)},
                                                    {"cy_px", cy_px.value_or(0.0)}};
  for (const auto& [name, value] : numbers) {
    FF_CHECK_OPTION(std::isfinite(value), name, "give a finite number");
  }
  // Sizes and focal lengths use 0 for "unset"; negative values are always a mistake.
  const std::pair<const char*, double> sizes[] = {{"focal_length_mm", focal_length_mm},
                                                  {"sensor_width_mm", sensor_width_mm},
                                                  {"sensor_height_mm", sensor_height_mm},
                                                  {"fx_px", fx_px},
                                                  {"fy_px", fy_px},
                                                  {"field_of_view_mm", field_of_view_mm},
                                                  {"magnification", magnification},
                                                  {"pixel_size_um", pixel_size_um}};
  for (const auto& [name, value] : sizes) {
    FF_CHECK_OPTION(value >= 0.0, name, "give a positive value (0 means unset)");
  }
  if (type == "pinhole") {
    FF_CHECK_OPTION(fx_px > 0.0 || (focal_length_mm > 0.0 && sensor_width_mm > 0.0),
                    "focal_length_mm",
                    "give focal_length_mm and sensor_width_mm, or fx_px (and fy_px)");
  } else {
    FF_CHECK_OPTION(field_of_view_mm > 0.0 || (magnification > 0.0 && pixel_size_um > 0.0),
                    "field_of_view_mm",
                    "give field_of_view_mm, or magnification and pixel_size_um");
  }
  if (!camera_from_world.empty()) {
    FF_CHECK_OPTION(camera_from_world.size() == 16 || camera_from_world.size() == 12,
                    "camera_from_world", "give 16 (4x4) or 12 (3x4) numbers, row-major");
    FF_CHECK_OPTION(AllFinite(camera_from_world), "camera_from_world", "give finite numbers");
    if (camera_from_world.size() == 16) {
      FF_CHECK_OPTION(camera_from_world[12] == 0.0 && camera_from_world[13] == 0.0 &&
                          camera_from_world[14] == 0.0 && camera_from_world[15] == 1.0,
                      "camera_from_world", "the last row of a 4x4 rigid transform is [0, 0, 0, 1]");
    }
    Eigen::Matrix3d r;
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 3; ++j)
        r(i, j) = camera_from_world[4 * static_cast<size_t>(i) + static_cast<size_t>(j)];
    }
    FF_CHECK_OPTION(
        (r * r.transpose() - Eigen::Matrix3d::Identity()).norm() < 1e-4 && r.determinant() > 0.0,
        "camera_from_world", "the 3x3 block must be a rotation (orthonormal, determinant +1)");
    return;
  }
  FF_CHECK_OPTION(position_mm.size() == 3 && AllFinite(position_mm), "position_mm",
                  "give three finite numbers [x, y, z]");
  FF_CHECK_OPTION(look_at_mm.size() == 3 && AllFinite(look_at_mm), "look_at_mm",
                  "give three finite numbers [x, y, z]");
  FF_CHECK_OPTION(up.size() == 3 && AllFinite(up) && ToVec3(up).norm() > 0.0, "up",
                  "give a non-zero direction [x, y, z]");
  const Eigen::Vector3d back = ToVec3(position_mm) - ToVec3(look_at_mm);
  FF_CHECK_OPTION(back.norm() > 1e-9, "look_at_mm", "look_at_mm must differ from position_mm");
  FF_CHECK_OPTION(back.normalized().cross(ToVec3(up).normalized()).norm() > 1e-6, "up",
                  "up must not be parallel to the viewing direction; pick another up vector");
}

CameraOptions ParseCamera(const recipe::Dict& dict) {
  CameraOptions o;
  o.type = dict.GetEnum("type", o.type, {"pinhole", "orthographic"});
  o.width_px = static_cast<int>(dict.GetInt("width_px", o.width_px));
  o.height_px = static_cast<int>(dict.GetInt("height_px", o.height_px));
  o.focal_length_mm = dict.GetDouble("focal_length_mm", o.focal_length_mm);
  o.sensor_width_mm = dict.GetDouble("sensor_width_mm", o.sensor_width_mm);
  o.sensor_height_mm = dict.GetDouble("sensor_height_mm", o.sensor_height_mm);
  o.fx_px = dict.GetDouble("fx_px", o.fx_px);
  o.fy_px = dict.GetDouble("fy_px", o.fy_px);
  if (dict.Has("cx_px")) o.cx_px = dict.GetDouble("cx_px", 0.0);
  if (dict.Has("cy_px")) o.cy_px = dict.GetDouble("cy_px", 0.0);
  o.k1 = dict.GetDouble("k1", o.k1);
  o.k2 = dict.GetDouble("k2", o.k2);
  o.k3 = dict.GetDouble("k3", o.k3);
  o.p1 = dict.GetDouble("p1", o.p1);
  o.p2 = dict.GetDouble("p2", o.p2);
  o.field_of_view_mm = dict.GetDouble("field_of_view_mm", o.field_of_view_mm);
  o.magnification = dict.GetDouble("magnification", o.magnification);
  o.pixel_size_um = dict.GetDouble("pixel_size_um", o.pixel_size_um);
  o.position_mm = dict.GetDoubles("position_mm", o.position_mm);
  o.look_at_mm = dict.GetDoubles("look_at_mm", o.look_at_mm);
  o.up = dict.GetDoubles("up", o.up);
  o.camera_from_world = dict.GetDoubles("camera_from_world", o.camera_from_world);
  dict.Checked([&] { o.Check(); });
  return o;
}

Camera::Camera(const CameraOptions& o) {
  o.Check();
  width_ = o.width_px;
  height_ = o.height_px;
  orthographic_ = o.type == "orthographic";
  cx_ = o.cx_px.value_or(0.5 * (width_ - 1));
  cy_ = o.cy_px.value_or(0.5 * (height_ - 1));
  if (orthographic_) {
    pixel_mm_ = o.field_of_view_mm > 0.0 ? o.field_of_view_mm / width_
                                         : o.pixel_size_um * 1e-3 / o.magnification;
  } else {
    fx_ = o.fx_px > 0.0 ? o.fx_px : o.focal_length_mm * width_ / o.sensor_width_mm;
    if (o.fy_px > 0.0) {
      fy_ = o.fy_px;
    } else if (o.fx_px <= 0.0 && o.sensor_height_mm > 0.0) {
      fy_ = o.focal_length_mm * height_ / o.sensor_height_mm;
    } else {
      fy_ = fx_;
    }
    k1_ = o.k1, k2_ = o.k2, k3_ = o.k3, p1_ = o.p1, p2_ = o.p2;
  }
  if (!o.camera_from_world.empty()) {
    Eigen::Matrix4d m = Eigen::Matrix4d::Identity();
    for (int i = 0; i < 3; ++i) {
      for (int j = 0; j < 4; ++j)
        m(i, j) = o.camera_from_world[4 * static_cast<size_t>(i) + static_cast<size_t>(j)];
    }
    camera_from_world_.matrix() = m;
    world_from_camera_ = camera_from_world_.inverse(Eigen::Isometry);
  } else {
    const Eigen::Vector3d eye = ToVec3(o.position_mm);
    const Eigen::Vector3d z = (eye - ToVec3(o.look_at_mm)).normalized();
    const Eigen::Vector3d x = ToVec3(o.up).cross(z).normalized();
    const Eigen::Vector3d y = z.cross(x);
    Eigen::Matrix3d r;
    r.col(0) = x;
    r.col(1) = y;
    r.col(2) = z;
    world_from_camera_.linear() = r;
    world_from_camera_.translation() = eye;
    camera_from_world_ = world_from_camera_.inverse(Eigen::Isometry);
  }
  ortho_direction_ = (-world_from_camera_.linear().col(2)).normalized().cast<float>();
}

Eigen::Matrix3d Camera::K() const {
  Eigen::Matrix3d k;
  k << fx_, 0.0, cx_, 0.0, fy_, cy_, 0.0, 0.0, 1.0;
  return k;
}

Eigen::Vector2d Camera::Distort(const Eigen::Vector2d& n) const {
  const double x = n.x(), y = n.y();
  const double r2 = x * x + y * y;
  const double radial = 1.0 + r2 * (k1_ + r2 * (k2_ + r2 * k3_));
  return {x * radial + 2.0 * p1_ * x * y + p2_ * (r2 + 2.0 * x * x),
          y * radial + p1_ * (r2 + 2.0 * y * y) + 2.0 * p2_ * x * y};
}

Eigen::Vector2d Camera::Undistort(const Eigen::Vector2d& d) const {
  if (k1_ == 0.0 && k2_ == 0.0 && k3_ == 0.0 && p1_ == 0.0 && p2_ == 0.0) return d;
  // Fixed point of x = (d - tangential(x)) / radial(x), started at d; a few
  // steps more than OpenCV's default 5, stopping once the forward map matches.
  Eigen::Vector2d n = d;
  for (int it = 0; it < 50; ++it) {
    const double x = n.x(), y = n.y();
    const double r2 = x * x + y * y;
    const double radial = 1.0 + r2 * (k1_ + r2 * (k2_ + r2 * k3_));
    const double tx = 2.0 * p1_ * x * y + p2_ * (r2 + 2.0 * x * x);
    const double ty = p1_ * (r2 + 2.0 * y * y) + 2.0 * p2_ * x * y;
    n = Eigen::Vector2d((d.x() - tx) / radial, (d.y() - ty) / radial);
    if ((Distort(n) - d).squaredNorm() < 1e-24) break;
  }
  return n;
}

Ray Camera::GenerateRay(double u, double v) const {
  Ray ray;
  const Eigen::Matrix3d& r = world_from_camera_.linear();
  if (orthographic_) {
    const Eigen::Vector3d local((u - cx_) * pixel_mm_, (cy_ - v) * pixel_mm_, 0.0);
    ray.origin = (world_from_camera_ * local).cast<float>();
    ray.direction = ortho_direction_;
    return ray;
  }
  // OpenCV frame (y down, z forward) -> ours (y up, z backward).
  const Eigen::Vector2d n = Undistort(Eigen::Vector2d((u - cx_) / fx_, (v - cy_) / fy_));
  const Eigen::Vector3d dir_camera = Eigen::Vector3d(n.x(), -n.y(), -1.0).normalized();
  ray.origin = world_from_camera_.translation().cast<float>();
  ray.direction = (r * dir_camera).normalized().cast<float>();
  return ray;
}

std::optional<Eigen::Vector2d> Camera::Project(const Eigen::Vector3d& world_point) const {
  const Eigen::Vector3d p = camera_from_world_ * world_point;
  if (orthographic_) return Eigen::Vector2d(cx_ + p.x() / pixel_mm_, cy_ - p.y() / pixel_mm_);
  if (!(p.z() < 0.0)) return std::nullopt;
  const Eigen::Vector2d d = Distort(Eigen::Vector2d(p.x() / -p.z(), -p.y() / -p.z()));
  return Eigen::Vector2d(fx_ * d.x() + cx_, fy_ * d.y() + cy_);
}

}  // namespace flawforge::render
