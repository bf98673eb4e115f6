#include "flawforge/pipeline/defect_quality.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <filesystem>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/real_defects.h"
#include "flawforge/image/io.h"
#include "flawforge/metrics/ssim.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::pipeline {
namespace fs = std::filesystem;
using nlohmann::json;

void DefectQualityOptions::Check() const {
  FF_CHECK_OPTION(!dataset.empty(), "dataset", "give the generated dataset's folder");
  FF_CHECK_OPTION(!real.empty(), "real", "give the real defect photos with masks (--real)");
  FF_CHECK_OPTION(!output_dir.empty(), "output_dir", "give the report folder (-o)");
  FF_CHECK_OPTION(crop >= 16 && crop <= 512, "crop", "use 16..512 pixels");
  FF_CHECK_OPTION(min_side >= 4 && min_side <= 4096, "min_side", "use 4..4096 pixels");
  FF_CHECK_OPTION(copy_ssim > 0 && copy_ssim <= 1, "copy_ssim", "use an SSIM in (0, 1]");
  FF_CHECK_OPTION(max_generated >= 0, "max_generated", "use 0 (all) or more");
}

namespace {

// A grey 8-bit crop of `image` (any depth, 1-4 channels) around `box`,
// `side` x `side` after resizing; the photo mirrored past its border.
cv::Mat CropAround(const cv::Mat& image, const cv::Rect& box, int min_side, int side,
                   double grow = 1.5) {
  cv::Mat grey = image;
  if (grey.channels() == 3) cv::cvtColor(grey, grey, cv::COLOR_BGR2GRAY);
  if (grey.channels() == 4) cv::cvtColor(grey, grey, cv::COLOR_BGRA2GRAY);
  if (grey.depth() == CV_16U) grey.convertTo(grey, CV_8U, 1.0 / 257.0);
  if (grey.depth() == CV_32F) grey.convertTo(grey, CV_8U, 255.0);
  const int s =
      std::max(min_side, static_cast<int>(std::lround(grow * std::max(box.width, box.height))));
  const cv::Point c(box.x + box.width / 2, box.y + box.height / 2);
  const cv::Rect want(c.x - s / 2, c.y - s / 2, s, s);
  const cv::Rect inside = want & cv::Rect(0, 0, grey.cols, grey.rows);
  cv::Mat out;
  cv::copyMakeBorder(grey(inside), out, inside.y - want.y, want.br().y - inside.br().y,
                     inside.x - want.x, want.br().x - inside.br().x, cv::BORDER_REFLECT_101);
  cv::resize(out, out, cv::Size(side, side), 0, 0, s > side ? cv::INTER_AREA : cv::INTER_LINEAR);
  return out;
}

// The tight crop of a defect alone: its bounding box with every pixel off its
// mask set to mid-grey, so that a copy compares equal whatever it was set into,
// and the mask cropped likewise; both `side` x `side`.
struct DefectCrop {
  cv::Mat grey, mask;
};
DefectCrop DefectOnly(const cv::Mat& image, const cv::Mat& mask, int side) {
  const cv::Rect box = cv::boundingRect(mask);
  DefectCrop d;
  d.grey = CropAround(image, box, 1, box.width >= box.height ? box.width : box.height, 1.0);
  d.mask = CropAround(mask, box, 1, d.grey.cols, 1.0) > 127;
  d.grey.setTo(cv::Scalar(128), ~d.mask);
  cv::resize(d.grey, d.grey, cv::Size(side, side), 0, 0, cv::INTER_LINEAR);
  cv::resize(d.mask, d.mask, cv::Size(side, side), 0, 0, cv::INTER_NEAREST);
  return d;
}

// Similarity of two cut-out defects: SSIM over the union of their masks only,
// the real one in each of its four flips (best of them), so that the grey
// backdrop, which a thin defect such as a crack is mostly made of, does not
// count as likeness.
double DefectSimilarity(const DefectCrop& gen, const std::array<DefectCrop, 4>& real) {
  double best = -1.0;
  for (const DefectCrop& r : real) {
    best = std::max(best, metrics::MaskedSsim(gen.grey, r.grey, gen.mask | r.mask, 255.0));
  }
  return best;
}

void WritePng(const fs::path& path, const cv::Mat& img) {
  std::vector<uchar> png;
  cv::imencode(".png", img, png);
  WriteFileAtomic(path, std::string(png.begin(), png.end()));
}

}  // namespace

DefectQualityResult RunDefectQuality(const DefectQualityOptions& o,
                                     const metrics::Extractor& extractor) {
  o.Check();
  if (!extractor.extract) {
    throw Error("FID and KID need a feature extractor", {},
                "give --model (a flawforge judge or pretrained backbone folder) or --features");
  }
  const fs::path root(o.dataset), out(o.output_dir);
  std::error_code ec;
  if (!fs::exists(dataset::ManifestPath(root), ec)) {
    throw Error("not a finished flawforge dataset (no manifest.sqlite)", root.string(),
                "give generate's output folder");
  }
  // The generated defects: sample image and instance mask files.
  struct Instance {
    std::string image, mask, type;
    int64_t index = 0;
  };
  std::vector<Instance> instances;
  for (const auto& r : dataset::ReadManifestRecords(dataset::ManifestPath(root))) {
    if (dataset::SampleMaskPath(r, 0).empty()) continue;  // no full-size sample
    for (size_t k = 0; k < r.defects.size(); ++k) {
      instances.push_back(
          {r.image_path, dataset::SampleMaskPath(r, k), r.defects[k].type, r.index});
    }
  }
  if (instances.empty()) {
    throw Error("the dataset holds no defect with its full-size image and mask", root.string(),
                "generate with the full-size samples written (the default) and defects");
  }
  if (o.max_generated > 0 && static_cast<int>(instances.size()) > o.max_generated) {
    std::vector<Instance> spread;
    spread.reserve(static_cast<size_t>(o.max_generated));
    for (int i = 0; i < o.max_generated; ++i) {
      spread.push_back(instances[static_cast<size_t>(i) * instances.size() / o.max_generated]);
    }
    instances = std::move(spread);
  }
  const dataset::RealDefectSet real = dataset::ReadRealDefects(o.real);

  const fs::path gen_dir = out / "crops" / "generated", real_dir = out / "crops" / "real";
  fs::create_directories(gen_dir, ec);
  fs::create_directories(real_dir, ec);
  if (ec) throw Error("cannot create the report folder: " + ec.message(), out.string());
  ThreadPool pool(o.threads);
  // Context crops (the defect and its surroundings) for FID / KID; the
  // defects alone (DefectOnly) for copies, since a copied defect sits in new
  // surroundings.
  std::vector<cv::Mat> gen(instances.size()), ref(real.items.size());
  std::vector<DefectCrop> gen_tight(instances.size()), ref_tight(real.items.size());
  std::vector<std::string> gen_paths(instances.size()), real_paths(real.items.size());
  ParallelFor(pool, 0, static_cast<int64_t>(instances.size()), [&](int64_t i) {
    const Instance& in = instances[static_cast<size_t>(i)];
    const cv::Mat img = image::Read((root / in.image).string());
    const cv::Mat mask = dataset::ReadBinaryMask((root / in.mask).string());
    gen[static_cast<size_t>(i)] = CropAround(img, cv::boundingRect(mask), o.min_side, o.crop);
    gen_tight[static_cast<size_t>(i)] = DefectOnly(img, mask, o.crop);
    char name[64];
    std::snprintf(name, sizeof(name), "%08lld_%zu.png", static_cast<long long>(in.index),
                  static_cast<size_t>(i));
    gen_paths[static_cast<size_t>(i)] = (gen_dir / name).string();
    WritePng(gen_paths[static_cast<size_t>(i)], gen[static_cast<size_t>(i)]);
  });
  ParallelFor(pool, 0, static_cast<int64_t>(real.items.size()), [&](int64_t i) {
    const dataset::RealDefect& d = real.items[static_cast<size_t>(i)];
    const cv::Mat img = image::Read(d.image_path);
    const cv::Mat mask = dataset::ReadBinaryMask(d.mask_path);
    ref[static_cast<size_t>(i)] = CropAround(img, cv::boundingRect(mask), o.min_side, o.crop);
    ref_tight[static_cast<size_t>(i)] = DefectOnly(img, mask, o.crop);
    real_paths[static_cast<size_t>(i)] =
        (real_dir / (d.type + "_" + fs::path(d.image_path).stem().string() + ".png")).string();
    WritePng(real_paths[static_cast<size_t>(i)], ref[static_cast<size_t>(i)]);
  });

  // Memorisation: the nearest real defect of each generated one
  // (DefectSimilarity of the tight crops).
  std::vector<std::array<DefectCrop, 4>> flips(ref_tight.size());
  for (size_t k = 0; k < ref_tight.size(); ++k) {
    for (int f = 0; f < 4; ++f) {
      DefectCrop& d = flips[k][static_cast<size_t>(f)];
      if (f == 0) {
        d = ref_tight[k];
        continue;
      }
      const int code = f == 1 ? 0 : f == 2 ? 1 : -1;
      cv::flip(ref_tight[k].grey, d.grey, code);
      cv::flip(ref_tight[k].mask, d.mask, code);
    }
  }
  std::vector<double> nearest(gen.size(), -1.0);
  std::vector<size_t> nearest_at(gen.size(), 0);
  ParallelFor(pool, 0, static_cast<int64_t>(gen.size()), [&](int64_t i) {
    for (size_t k = 0; k < ref.size(); ++k) {
      const double s = DefectSimilarity(gen_tight[static_cast<size_t>(i)], flips[k]);
      if (s > nearest[static_cast<size_t>(i)]) {
        nearest[static_cast<size_t>(i)] = s;
        nearest_at[static_cast<size_t>(i)] = k;
      }
    }
  });
  DefectQualityResult result;
  result.generated = static_cast<int64_t>(gen.size());
  result.real = static_cast<int64_t>(ref.size());
  int64_t copies = 0;
  json pairs = json::array();
  std::vector<size_t> order(gen.size());
  for (size_t i = 0; i < order.size(); ++i) order[i] = i;
  std::sort(order.begin(), order.end(),
            [&](size_t a, size_t b) { return nearest[a] > nearest[b]; });
  for (size_t i : order) {
    if (nearest[i] >= o.copy_ssim) ++copies;
    pairs.push_back({{"generated", fs::relative(gen_paths[i], out).string()},
                     {"type", instances[i].type},
                     {"nearest_real", fs::relative(real_paths[nearest_at[i]], out).string()},
                     {"ssim", nearest[i]}});
  }
  std::vector<double> sorted = nearest;
  std::sort(sorted.begin(), sorted.end());
  result.median_nearest_ssim = sorted[sorted.size() / 2];
  result.near_copy_share = static_cast<double>(copies) / static_cast<double>(gen.size());
  WriteFileAtomic(out / "memorisation.json",
                  json{{"copy_ssim", o.copy_ssim},
                       {"near_copies", copies},
                       {"share", result.near_copy_share},
                       {"median_nearest_ssim", result.median_nearest_ssim},
                       {"pairs", pairs}}
                          .dump(1) +
                      "\n");

  // FID / KID between the crop sets (real = A, the reference).
  metrics::MetricsOptions mo;
  mo.a = real_dir.string();
  mo.b = gen_dir.string();
  mo.output_dir = (out / "distribution").string();
  mo.pairing = "none";
  mo.threads = o.threads;
  const metrics::MetricsResult m = metrics::RunMetrics(mo, extractor);
  const json& d = m.json.at("distribution");
  result.fid = d["fid"].is_number() ? d["fid"].get<double>() : std::nan("");
  result.kid = d["kid"].value("mean", std::nan(""));
  result.json = {{"generated_defects", result.generated},
                 {"real_defects", result.real},
                 {"crop", o.crop},
                 {"fid", d["fid"]},
                 {"kid", d["kid"]},
                 {"precision", d["precision"]},
                 {"recall", d["recall"]},
                 {"extractor", extractor.info},
                 {"memorisation",
                  {{"copy_ssim", o.copy_ssim},
                   {"near_copies", copies},
                   {"share", result.near_copy_share},
                   {"median_nearest_ssim", result.median_nearest_ssim}}}};
  WriteFileAtomic(out / "metrics.json", result.json.dump(2) + "\n");
  return result;
}

}  // namespace flawforge::pipeline
