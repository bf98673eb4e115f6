// flawforge metrics A B -o DIR: SSIM / MS-SSIM / PSNR between paired images and
// FID / KID / precision-recall / Inception Score between feature sets.
#include <cstdio>
#include <filesystem>

#include "flawforge/exe/commands.h"
#include "flawforge/learn/feature_extractor.h"
#include "flawforge/learn/train.h"
#include "flawforge/metrics/compare.h"
#include "flawforge/pipeline/defect_quality.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::exe {
namespace {

namespace fs = std::filesystem;

struct MetricsCommandOptions {
  metrics::MetricsOptions metrics;
  learn::FeatureExtractorOptions features;
  std::string model_dir;
};

std::string FileSha256(const std::string& path) { return Sha256Hex(ReadFile(path)); }

metrics::Extractor MakeExtractor(const MetricsCommandOptions& o) {
  metrics::Extractor ex;
  if (!o.features.model_path.empty() && !o.model_dir.empty()) {
    throw Error("--features and --model both given", {}, "choose one feature extractor");
  }
  if (!o.features.model_path.empty()) {
    const learn::FeatureExtractorOptions fo = o.features;
    fo.Check();
    ex.info = {{"kind", "torchscript"},
               {"path", fo.model_path},
               {"sha256", FileSha256(fo.model_path)},
               {"input_size", fo.input_size},
               {"normalize", fo.normalize}};
    ex.extract = [fo](const std::vector<std::string>& paths) {
      const learn::ExtractedFeatures f = learn::ExtractTorchScriptFeatures(fo, paths);
      return metrics::Features{f.features, f.probabilities};
    };
  } else if (!o.model_dir.empty()) {
    const std::string model_pt = (fs::path(o.model_dir) / "model.pt").string();
    const std::string dir = o.model_dir;
    const int threads = o.metrics.threads;
    ex.info = {{"kind", "flawforge_model"},
               {"path", model_pt},
               {"sha256", FileSha256(model_pt)},
               {"output", "penultimate features (after global average pooling)"}};
    ex.extract = [dir, threads](const std::vector<std::string>& paths) {
      const auto rows = learn::ExtractFeatures(dir, paths, threads);
      metrics::Features f;
      const auto d = rows.empty() ? 0 : static_cast<Eigen::Index>(rows[0].size());
      f.features.resize(static_cast<Eigen::Index>(rows.size()), d);
      for (size_t i = 0; i < rows.size(); ++i) {
        for (Eigen::Index k = 0; k < d; ++k) {
          f.features(static_cast<Eigen::Index>(i), k) = rows[i][static_cast<size_t>(k)];
        }
      }
      return f;
    };
  }
  return ex;
}

}  // namespace

void AddMetricsCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "metrics",
      "Image similarity between two image sets: SSIM, MS-SSIM, PSNR (paired) and FID, KID, "
      "precision/recall, IS (with a feature extractor)");
  auto o = std::make_shared<MetricsCommandOptions>();
  cmd->add_option("A", o->metrics.a, "Reference images (e.g. real): folder or quoted glob")
      ->required();
  cmd->add_option("B", o->metrics.b, "Compared images (e.g. synthetic): folder or quoted glob")
      ->required();
  cmd->add_option("-o,--output", o->metrics.output_dir, "Folder for metrics.json")->required();
  cmd->add_option("--pairing", o->metrics.pairing,
                  "auto | path | order | none (how images are paired for SSIM/PSNR)");
  cmd->add_option("--data-range", o->metrics.data_range,
                  "Span of pixel values for SSIM/PSNR (1 for float, 255 for 8-bit); default "
                  "from the pixel type");
  cmd->add_option("--features", o->features.model_path,
                  "TorchScript feature extractor (e.g. Inception-v3, see docs/judge.md)");
  cmd->add_option("--model", o->model_dir,
                  "flawforge model folder (flawforge train): its penultimate features");
  cmd->add_option("--input-size", o->features.input_size, "Extractor input side (default 299)");
  cmd->add_option("--normalize", o->features.normalize,
                  "Extractor input normalisation: imagenet | unit | symmetric");
  cmd->add_option("--kid-subsets", o->metrics.kid.subsets, "KID subsets (default 100)");
  cmd->add_option("--kid-subset-size", o->metrics.kid.subset_size,
                  "KID subset size (default 1000, capped at the set size)");
  cmd->add_option("--threads", o->metrics.threads, "Worker threads (default: all cores)");
  cmd->callback([o] {
    o->features.threads = o->metrics.threads;
    const metrics::MetricsResult r = metrics::RunMetrics(o->metrics, MakeExtractor(*o));
    std::printf("%swrote %s\n", r.table.c_str(),
                (fs::path(o->metrics.output_dir) / "metrics.json").string().c_str());
  });
}

void AddDefectQualityCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "defect-quality",
      "How close a dataset's defects are to real ones: FID / KID of defect crops, and the share "
      "of generated defects that copy a real one (nearest by SSIM)");
  auto q = std::make_shared<pipeline::DefectQualityOptions>();
  auto o = std::make_shared<MetricsCommandOptions>();
  cmd->add_option("dataset", q->dataset, "Generated dataset folder")->required();
  cmd->add_option("--real", q->real,
                  "Real defect photos with masks (for route 3: the generator's training defects)")
      ->required();
  cmd->add_option("-o,--output", q->output_dir, "Report folder")->required();
  cmd->add_option("--model", o->model_dir,
                  "flawforge model folder (train): its penultimate features for FID / KID");
  cmd->add_option("--features", o->features.model_path, "Or a TorchScript feature extractor");
  cmd->add_option("--input-size", o->features.input_size, "Extractor input side (default 299)");
  cmd->add_option("--crop", q->crop, "Crop side, pixels (default 64)");
  cmd->add_option("--copy-ssim", q->copy_ssim,
                  "SSIM at which a generated crop counts as a copy (default 0.8)");
  cmd->add_option("--threads", q->threads, "Worker threads (default: all cores)");
  cmd->callback([q, o] {
    o->metrics.threads = q->threads;
    o->features.threads = q->threads;
    const pipeline::DefectQualityResult r = pipeline::RunDefectQuality(*q, MakeExtractor(*o));
    std::printf(
        "%lld generated and %lld real defect crops: FID %.3f, KID %.5f; near-copies "
        "(SSIM >= %.2f) %.1f %%, median nearest SSIM %.3f\nwrote %s\n",
        static_cast<long long>(r.generated), static_cast<long long>(r.real), r.fid, r.kid,
        q->copy_ssim, 100.0 * r.near_copy_share, r.median_nearest_ssim,
        (fs::path(q->output_dir) / "metrics.json").string().c_str());
  });
}

}  // namespace flawforge::exe
