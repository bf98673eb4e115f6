#include "flawforge/metrics/compare.h"

#include <glob.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "flawforge/image/io.h"
#include "flawforge/metrics/ssim.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::metrics {
namespace {

namespace fs = std::filesystem;

bool IsImage(const fs::path& p) {
  std::string ext = p.extension().string();
  std::transform(ext.begin(), ext.end(), ext.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  static const std::set<std::string> kExts = {".png",  ".jpg", ".jpeg", ".tif",
                                              ".tiff", ".exr", ".bmp"};
  return kExts.count(ext) > 0 && !IsTempFileName(p.filename().string());
}

bool HasWildcard(const std::string& s) { return s.find_first_of("*?[") != std::string::npos; }

nlohmann::json Num(double v) { return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json(); }

struct Stats {
  double mean = 0, std = 0, min = 0, max = 0;
  int64_t n = 0;
};
Stats Summarise(const std::vector<double>& v) {
  Stats s;
  std::vector<double> f;
  for (double x : v) {
    if (std::isfinite(x)) f.push_back(x);
  }
  s.n = static_cast<int64_t>(f.size());
  if (f.empty()) return s;
  s.min = *std::min_element(f.begin(), f.end());
  s.max = *std::max_element(f.begin(), f.end());
  for (double x : f) s.mean += x;
  s.mean /= static_cast<double>(f.size());
  for (double x : f) s.std += (x - s.mean) * (x - s.mean);
  s.std = std::sqrt(s.std / static_cast<double>(f.size()));
  return s;
}
nlohmann::json ToJson(const Stats& s) {
  if (s.n == 0) return nullptr;
  return {{"mean", s.mean}, {"std", s.std}, {"min", s.min}, {"max", s.max}, {"n", s.n}};
}

double RangeFor(const cv::Mat& m, double given) {
  if (given > 0) return given;
  switch (m.depth()) {
    case CV_8U:
      return 255.0;
    case CV_16U:
      return 65535.0;
    default:
      return 1.0;
  }
}

std::string Fixed(double v, int digits) {
  if (!std::isfinite(v)) return "-";
  char buf[64];
  std::snprintf(buf, sizeof(buf), "%.*f", digits, v);
  return buf;
}

}  // namespace

ImageSet ListImages(const std::string& source) {
  ImageSet set;
  std::vector<std::pair<std::string, std::string>> found;  // (relative, path)
  if (!HasWildcard(source)) {
    std::error_code ec;
    if (!fs::is_directory(source, ec)) {
      throw Error("not a folder (nor a glob pattern) of images", source,
                  "give a folder (searched recursively) or a quoted glob such as 'real/*.png'");
    }
    for (auto it = fs::recursive_directory_iterator(source, ec);
         !ec && it != fs::recursive_directory_iterator(); it.increment(ec)) {
      if (it->is_regular_file() && IsImage(it->path())) {
        found.emplace_back(fs::relative(it->path(), source).generic_string(), it->path().string());
      }
    }
    if (ec) throw Error("cannot list the folder: " + ec.message(), source, "check permissions");
  } else {
    // Base: the directory part before the first component with a wildcard.
    const fs::path pattern(source);
    fs::path base;
    for (const auto& part : pattern) {
      if (HasWildcard(part.string())) break;
      base /= part;
    }
    glob_t g{};
    const int rc = glob(source.c_str(), 0, nullptr, &g);
    if (rc == 0) {
      for (size_t i = 0; i < g.gl_pathc; ++i) {
        const fs::path p(g.gl_pathv[i]);
        std::error_code ec;
        if (fs::is_regular_file(p, ec) && IsImage(p)) {
          found.emplace_back(
              base.empty() ? p.generic_string() : fs::relative(p, base).generic_string(),
              p.string());
        }
      }
    }
    globfree(&g);
  }
  if (found.empty()) {
    throw Error("no images found", source,
                "give a folder or glob with .png/.jpg/.tif/.exr/.bmp files");
  }
  std::sort(found.begin(), found.end());
  for (auto& [rel, path] : found) {
    set.relative.push_back(rel);
    set.paths.push_back(path);
  }
  return set;
}

void MetricsOptions::Check() const {
  if (a.empty() || b.empty()) throw Error("give two image sets, A and B");
  if (output_dir.empty()) throw Error("no output folder", {}, "pass -o DIR").WithField("output");
  if (pairing != "auto" && pairing != "path" && pairing != "order" && pairing != "none") {
    throw Error("unknown pairing '" + pairing + "'", {}, "use auto, path, order or none")
        .WithField("pairing");
  }
  FF_CHECK_OPTION(data_range >= 0.0 && std::isfinite(data_range), "data_range",
                  "give the span of pixel values (1 for float, 255 for 8-bit) or 0 for automatic");
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a positive count");
  FF_CHECK_OPTION(pr_k >= 1, "pr_k", "use k >= 1 (3 in Kynkäänniemi et al.)");
  FF_CHECK_OPTION(is_splits >= 1, "is_splits", "use at least 1 split (10 by convention)");
  kid.Check();
}

MetricsResult RunMetrics(const MetricsOptions& o, const Extractor& extractor) {
  o.Check();
  const ImageSet a = ListImages(o.a), b = ListImages(o.b);
  ThreadPool pool(o.threads);

  // Pairing.
  std::string pairing = o.pairing;
  if (pairing == "auto") {
    if (a.relative == b.relative) {
      pairing = "path";
    } else if (a.paths.size() == b.paths.size()) {
      pairing = "order";
    } else if (extractor.extract) {
      pairing = "none";
    } else {
      throw Error("cannot pair the images: A has " + std::to_string(a.paths.size()) + " and B " +
                      std::to_string(b.paths.size()) + ", and no feature extractor is given",
                  o.b,
                  "give as many images in each set for SSIM/PSNR, or --features model.pt for "
                  "FID/KID");
    }
  }
  std::vector<std::pair<size_t, size_t>> pairs;
  if (pairing == "path") {
    std::map<std::string, size_t> in_b;
    for (size_t i = 0; i < b.relative.size(); ++i) in_b[b.relative[i]] = i;
    for (size_t i = 0; i < a.relative.size(); ++i) {
      const auto it = in_b.find(a.relative[i]);
      if (it == in_b.end()) {
        throw Error("pairing by path: " + a.relative[i] + " is in A but not in B", o.b,
                    "give both sets the same relative paths, or use --pairing order");
      }
      pairs.emplace_back(i, it->second);
    }
    if (a.relative.size() != b.relative.size()) {
      throw Error("pairing by path: B holds images that A does not", o.b,
                  "give both sets the same relative paths");
    }
  } else if (pairing == "order") {
    if (a.paths.size() != b.paths.size()) {
      throw Error("pairing by sorted order needs as many images in A (" +
                      std::to_string(a.paths.size()) + ") as in B (" +
                      std::to_string(b.paths.size()) + ")",
                  o.b, "give both sets the same number of images");
    }
    for (size_t i = 0; i < a.paths.size(); ++i) pairs.emplace_back(i, i);
  }

  nlohmann::json j;
  j["a"] = {{"source", o.a}, {"images", a.paths.size()}};
  j["b"] = {{"source", o.b}, {"images", b.paths.size()}};
  j["pairing"] = pairing;
  std::string table;
  table += "A: " + o.a + " (" + std::to_string(a.paths.size()) + " images)\n";
  table += "B: " + o.b + " (" + std::to_string(b.paths.size()) + " images)\n";

  if (!pairs.empty()) {
    std::vector<double> ssim, msssim, psnr;
    nlohmann::json per_pair = nlohmann::json::array();
    int64_t msssim_skipped = 0, identical = 0;
    std::set<double> ranges;
    for (const auto& [ia, ib] : pairs) {
      const cv::Mat x = image::Read(a.paths[ia]), y = image::Read(b.paths[ib]);
      if (x.size() != y.size() || x.channels() != y.channels() || x.depth() != y.depth()) {
        throw Error("the images of a pair differ in size, channels or pixel type: " + a.paths[ia] +
                        " and " + b.paths[ib],
                    b.paths[ib], "compare images of one size and type (or use --pairing none)");
      }
      const double range = RangeFor(x, o.data_range);
      ranges.insert(range);
      double s = 0, m = std::numeric_limits<double>::quiet_NaN(), p = 0;
      try {
        s = Ssim(x, y, range, &pool);
        if (std::min(x.rows, x.cols) >= kSsimWindow * 16) {
          m = MsSsim(x, y, range, &pool);
        } else {
          ++msssim_skipped;
        }
        p = Psnr(x, y, range);
      } catch (const Error& e) {
        throw e.WithWhere(a.paths[ia] + " vs " + b.paths[ib]);
      }
      if (std::isinf(p)) ++identical;
      ssim.push_back(s);
      msssim.push_back(m);
      psnr.push_back(p);
      per_pair.push_back({{"a", a.relative[ia]},
                          {"b", b.relative[ib]},
                          {"ssim", s},
                          {"ms_ssim", Num(m)},
                          {"psnr_db", Num(p)}});
    }
    nlohmann::json paired;
    paired["pairs"] = pairs.size();
    paired["data_range"] = ranges.size() == 1
                               ? nlohmann::json(*ranges.begin())
                               : nlohmann::json(std::vector<double>(ranges.begin(), ranges.end()));
    paired["ssim"] = ToJson(Summarise(ssim));
    paired["ms_ssim"] = ToJson(Summarise(msssim));
    paired["ms_ssim_skipped"] = msssim_skipped;  // images smaller than 176 px
    paired["psnr_db"] = ToJson(Summarise(psnr));
    paired["psnr_identical_pairs"] = identical;  // PSNR infinite, left out of the mean
    paired["per_pair"] = per_pair;
    j["paired"] = paired;
    const Stats ss = Summarise(ssim), ms = Summarise(msssim), ps = Summarise(psnr);
    table += "pairs: " + std::to_string(pairs.size()) + " (by " + pairing + ")\n";
    table += "  SSIM      mean " + Fixed(ss.mean, 4) + "  min " + Fixed(ss.min, 4) + "  max " +
             Fixed(ss.max, 4) + "\n";
    table += "  MS-SSIM   " +
             (ms.n > 0 ? "mean " + Fixed(ms.mean, 4) : std::string("- (images under 176 px)")) +
             "\n";
    table += "  PSNR      " +
             (ps.n > 0 ? "mean " + Fixed(ps.mean, 2) + " dB" : std::string("- (identical)")) +
             (identical > 0 ? " (" + std::to_string(identical) + " identical pairs left out)"
                            : std::string()) +
             "\n";
  } else {
    j["paired"] = nullptr;
    table += "pairs: none (distribution metrics only)\n";
  }

  if (extractor.extract) {
    j["extractor"] = extractor.info;
    const Features fa = extractor.extract(a.paths), fb = extractor.extract(b.paths);
    if (fa.features.rows() != static_cast<Eigen::Index>(a.paths.size()) ||
        fb.features.rows() != static_cast<Eigen::Index>(b.paths.size())) {
      throw InternalError("feature extractor returned the wrong number of rows");
    }
    nlohmann::json d;
    d["feature_dim"] = fa.features.cols();
    d["fid"] = Num(Fid(fa.features, fb.features));
    const KidResult kid = Kid(fa.features, fb.features, o.kid, &pool);
    d["kid"] = {{"mean", kid.mean},
                {"std", kid.std},
                {"subsets", kid.subsets},
                {"subset_size", kid.subset_size}};
    const PrecisionRecall pr = ImprovedPrecisionRecall(fa.features, fb.features, o.pr_k, &pool);
    d["precision"] = pr.precision;
    d["recall"] = pr.recall;
    d["k"] = pr.k;
    table += "features: " + extractor.info.value("path", std::string("?")) + " (" +
             std::to_string(fa.features.cols()) + "-d)\n";
    table += "  FID       " + Fixed(d["fid"].is_null() ? NAN : d["fid"].get<double>(), 3) + "\n";
    table += "  KID       " + Fixed(kid.mean, 5) + " ± " + Fixed(kid.std, 5) + "\n";
    table += "  precision " + Fixed(pr.precision, 3) + "  recall " + Fixed(pr.recall, 3) +
             " (k = " + std::to_string(pr.k) + ")\n";
    if (fa.probabilities.size() > 0 && fb.probabilities.size() > 0) {
      nlohmann::json is;
      const std::vector<std::pair<std::string, const Eigen::MatrixXd*>> sets = {
          {"a", &fa.probabilities}, {"b", &fb.probabilities}};
      for (const auto& [name, p] : sets) {
        const int splits = static_cast<int>(std::min<Eigen::Index>(o.is_splits, p->rows()));
        const InceptionScore s = ComputeInceptionScore(*p, splits);
        is[name] = {{"mean", s.mean}, {"std", s.std}, {"splits", s.splits}};
        table += "  IS (" + name + ")    " + Fixed(s.mean, 3) + " ± " + Fixed(s.std, 3) + "\n";
      }
      d["inception_score"] = is;
    } else {
      d["inception_score"] = nullptr;  // the extractor gives no class probabilities
    }
    j["distribution"] = d;
  } else {
    j["extractor"] = nullptr;
    j["distribution"] = nullptr;
  }
  WriteFileAtomic(fs::path(o.output_dir) / "metrics.json", j.dump(2) + "\n");
  return {j, table};
}

}  // namespace flawforge::metrics
