#include "flawforge/ps/normal_io.h"

#include <matio.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <memory>
#include <mutex>
#include <numbers>
#include <opencv2/imgproc.hpp>
#include <string>
#include <vector>

#include "flawforge/image/io.h"
#include "flawforge/ps/mat_check.h"
#include "flawforge/util/error.h"

namespace flawforge::ps {
namespace {

void CheckNormalMap(const cv::Mat& normal) {
  FF_CHECK_MSG(normal.type() == CV_32FC3, "normal map must be CV_32FC3 (x, y, z)");
}

// (x, y, z) <-> OpenCV's BGR order of RGB files.
cv::Mat SwapRB(const cv::Mat& image) {
  cv::Mat out;
  cv::cvtColor(image, out, cv::COLOR_RGB2BGR);
  return out;
}

// Zeroes normals far from unit length and renormalises the rest.
void CleanNormals(cv::Mat& normal) {
  for (int r = 0; r < normal.rows; ++r) {
    cv::Vec3f* n = normal.ptr<cv::Vec3f>(r);
    for (int c = 0; c < normal.cols; ++c) {
      const float len = static_cast<float>(cv::norm(n[c]));
      n[c] = (len >= 0.5f && len <= 1.5f) ? n[c] / len : cv::Vec3f(0, 0, 0);
    }
  }
}

struct MatCloser {
  void operator()(mat_t* m) const { Mat_Close(m); }
};
struct VarFreer {
  void operator()(matvar_t* v) const { Mat_VarFree(v); }
};
using MatFile = std::unique_ptr<mat_t, MatCloser>;
using MatVar = std::unique_ptr<matvar_t, VarFreer>;

// matio reports damage (a compressed variable cut short, a bad header)
// through its log and may still return a variable, its data partly zeros:
// what it logs at warning level or worse while this thread reads a file is
// collected here, and the read fails if there is any.
thread_local std::string* t_matio_log = nullptr;

void MatioLog(int level, char* message) {
  // matio's levels: 1 error, 2 critical, 4 warning, 8 message, 16 debug.
  if (t_matio_log != nullptr && level <= 4 && message != nullptr) {
    if (!t_matio_log->empty()) *t_matio_log += "; ";
    *t_matio_log += message;
  }
}

// Collects matio's complaints during its lifetime (see MatioLog).
class MatioComplaints {
 public:
  MatioComplaints() {
    static std::once_flag once;
    std::call_once(once, [] { Mat_LogInitFunc("flawforge", MatioLog); });
    t_matio_log = &text_;
  }
  ~MatioComplaints() { t_matio_log = nullptr; }
  MatioComplaints(const MatioComplaints&) = delete;
  MatioComplaints& operator=(const MatioComplaints&) = delete;
  // Throws flawforge::Error naming `path` when matio complained.
  void Check(const std::string& path) const {
    if (text_.empty()) return;
    throw Error("the MATLAB file is damaged or cut short (matio: " + text_.substr(0, 300) + ")",
                path, "replace it with a complete copy (save it again from MATLAB)");
  }

 private:
  std::string text_;
};

bool IsNormalArray(const matvar_t* v) {
  return v != nullptr && v->rank == 3 && v->dims[2] == 3 && v->isComplex == 0 &&
         (v->class_type == MAT_C_DOUBLE || v->class_type == MAT_C_SINGLE);
}

}  // namespace

void WriteNormalPng(const std::string& path, const cv::Mat& normal) {
  CheckNormalMap(normal);
  cv::Mat encoded;
  normal.convertTo(encoded, CV_32FC3, 0.5, 0.5);
  image::Write(path, image::ToFixed(SwapRB(encoded), 16, image::ColorSpace::kLinear));
}

void WriteNormalExr(const std::string& path, const cv::Mat& normal) {
  CheckNormalMap(normal);
  image::Write(path, SwapRB(normal));
}

cv::Mat ReadNormalsMat(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error("normal file does not exist", path, "check the --gt path");
  }
  // Before matio sees the file: it allocates whatever sizes the file claims.
  CheckMatFile(path);
  MatioComplaints complaints;
  MatFile file(Mat_Open(path.c_str(), MAT_ACC_RDONLY));
  if (!file) {
    throw Error("not a readable MATLAB file", path,
                "save it from MATLAB with save(..., '-v7') or give a PNG/EXR/PFM normal map");
  }
  MatVar var(Mat_VarRead(file.get(), "Normal_gt"));
  if (!var) {
    // No DiLiGenT name: take the only H x W x 3 array.
    Mat_Rewind(file.get());
    std::string found;
    int count = 0;
    while (matvar_t* info = Mat_VarReadNextInfo(file.get())) {
      MatVar owned(info);
      if (IsNormalArray(info) && info->name != nullptr) {
        found = info->name;
        ++count;
      }
    }
    if (count != 1) {
      throw Error(count == 0
                      ? "the MATLAB file holds no variable 'Normal_gt' and no H x W x 3 array"
                      : "the MATLAB file holds several H x W x 3 arrays and no 'Normal_gt'",
                  path, "store the normals as an H x W x 3 double array named Normal_gt");
    }
    var.reset(Mat_VarRead(file.get(), found.c_str()));
  }
  complaints.Check(path);
  if (!var || !IsNormalArray(var.get()) || var->data == nullptr) {
    throw Error("'Normal_gt' is not an H x W x 3 real single or double array", path,
                "store the normals as an H x W x 3 double array named Normal_gt");
  }
  const int h = static_cast<int>(var->dims[0]), w = static_cast<int>(var->dims[1]);
  cv::Mat out(h, w, CV_32FC3);
  const size_t plane = static_cast<size_t>(h) * w;
  // MATLAB is column-major: element (r, c, k) is at r + c * h + k * h * w.
  for (int r = 0; r < h; ++r) {
    cv::Vec3f* o = out.ptr<cv::Vec3f>(r);
    for (int c = 0; c < w; ++c) {
      for (int k = 0; k < 3; ++k) {
        const size_t i = static_cast<size_t>(r) + static_cast<size_t>(c) * h + k * plane;
        o[c][k] = var->class_type == MAT_C_DOUBLE
                      ? static_cast<float>(static_cast<const double*>(var->data)[i])
                      : static_cast<const float*>(var->data)[i];
      }
    }
  }
  CleanNormals(out);
  return out;
}

cv::Mat ReadNormals(const std::string& path) {
  std::string ext = std::filesystem::path(path).extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return std::tolower(c); });
  if (ext == ".mat") return ReadNormalsMat(path);
  if (ext != ".png" && ext != ".exr" && ext != ".pfm") {
    throw Error("unknown normal-map format '" + ext + "'", path,
                "give a .png (16-bit), .exr, .pfm or .mat (MATLAB) normal map");
  }
  const cv::Mat raw = image::Read(path);
  if (raw.channels() != 3) {
    throw Error(
        "a normal map needs 3 channels (RGB = x, y, z), this has " + std::to_string(raw.channels()),
        path, "write normals as an RGB image");
  }
  cv::Mat out;
  if (raw.depth() == CV_8U || raw.depth() == CV_16U) {
    raw.convertTo(out, CV_32FC3, 2.0 / (raw.depth() == CV_8U ? 255.0 : 65535.0), -1.0);
  } else {
    raw.convertTo(out, CV_32FC3);
  }
  out = SwapRB(out);
  CleanNormals(out);
  return out;
}

cv::Mat AngularErrorMap(const cv::Mat& estimate, const cv::Mat& truth, const cv::Mat& mask) {
  CheckNormalMap(estimate);
  CheckNormalMap(truth);
  if (estimate.size() != truth.size()) {
    throw Error("the ground-truth normals are " + std::to_string(truth.cols) + "x" +
                    std::to_string(truth.rows) + " but the estimate is " +
                    std::to_string(estimate.cols) + "x" + std::to_string(estimate.rows),
                {}, "give ground truth for the same images");
  }
  FF_CHECK(mask.empty() || (mask.type() == CV_8UC1 && mask.size() == estimate.size()));
  cv::Mat out(estimate.size(), CV_32FC1, cv::Scalar(-1.0f));
  for (int r = 0; r < estimate.rows; ++r) {
    const cv::Vec3f* a = estimate.ptr<cv::Vec3f>(r);
    const cv::Vec3f* b = truth.ptr<cv::Vec3f>(r);
    const uint8_t* m = mask.empty() ? nullptr : mask.ptr<uint8_t>(r);
    float* o = out.ptr<float>(r);
    for (int c = 0; c < estimate.cols; ++c) {
      if (m != nullptr && m[c] == 0) continue;
      const double la = cv::norm(a[c]), lb = cv::norm(b[c]);
      if (la < 0.5 || lb < 0.5) continue;
      // atan2 of |a x b| and a.b stays accurate for small angles, unlike acos.
      const cv::Vec3d da(a[c]), db(b[c]);
      const double angle = std::atan2(cv::norm(da.cross(db)), da.dot(db));
      o[c] = static_cast<float>(angle * 180.0 / std::numbers::pi);
    }
  }
  return out;
}

AngularErrorStats AngularError(const cv::Mat& estimate, const cv::Mat& truth, const cv::Mat& mask) {
  const cv::Mat map = AngularErrorMap(estimate, truth, mask);
  std::vector<float> values;
  double sum = 0.0;
  for (int r = 0; r < map.rows; ++r) {
    const float* e = map.ptr<float>(r);
    for (int c = 0; c < map.cols; ++c) {
      if (e[c] < 0.0f) continue;
      values.push_back(e[c]);
      sum += e[c];
    }
  }
  if (values.empty()) {
    throw Error("no pixel has a normal in both the estimate and the ground truth inside the mask",
                {}, "check that the ground truth and the mask belong to these images");
  }
  AngularErrorStats s;
  s.pixels = static_cast<int64_t>(values.size());
  s.mean_deg = sum / static_cast<double>(values.size());
  const size_t mid = values.size() / 2;
  std::nth_element(values.begin(), values.begin() + mid, values.end());
  double median = values[mid];
  if (values.size() % 2 == 0) {
    median = 0.5 * (median + *std::max_element(values.begin(), values.begin() + mid));
  }
  s.median_deg = median;
  return s;
}

}  // namespace flawforge::ps
