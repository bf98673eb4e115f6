#include "flawforge/pipeline/export.h"

#include <filesystem>

#include "flawforge/dataset/manifest.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::pipeline {
namespace fs = std::filesystem;

void ExportOptions::Check() const {
  FF_CHECK_OPTION(!dataset.empty(), "dataset", "give the dataset folder to export");
  FF_CHECK_OPTION(!output_dir.empty(), "output_dir", "give the new dataset's folder (-o)");
  FF_CHECK_OPTION(reviewed || !include_unreviewed, "include_unreviewed",
                  "--include-unreviewed goes with --reviewed");
}

ExportResult RunExport(const ExportOptions& o) {
  o.Check();
  const fs::path in(o.dataset), out(o.output_dir);
  std::error_code ec;
  if (fs::exists(dataset::JournalPath(in), ec)) {
    throw Error("this dataset is unfinished", in.string(),
                "finish it with flawforge generate --resume first");
  }
  if (!fs::exists(dataset::ManifestPath(in), ec)) {
    throw Error("not a flawforge dataset (no manifest.sqlite)", in.string(),
                "give generate's output folder");
  }
  if (fs::exists(out, ec) && !fs::is_empty(out, ec)) {
    throw Error("the export folder is not empty", out.string(), "choose a new or empty folder");
  }
  if (fs::weakly_canonical(in, ec) == fs::weakly_canonical(out, ec)) {
    throw Error("the export folder is the dataset itself", out.string(), "choose a new folder");
  }
  dataset::DatasetMeta meta = dataset::ReadManifestMeta(dataset::ManifestPath(in));
  const auto reviews = dataset::ReadReviews(dataset::ManifestPath(in));
  ExportResult result;
  std::vector<dataset::SampleRecord> kept;
  for (auto& r : dataset::ReadManifestRecords(dataset::ManifestPath(in))) {
    if (o.reviewed && !r.defects.empty()) {
      const auto it = reviews.find(r.index);
      const std::string decision = it == reviews.end() ? "" : it->second;
      if (decision == "reject") {
        ++result.rejected;
        continue;
      }
      if (decision.empty() && !o.include_unreviewed) {
        ++result.unreviewed;
        continue;
      }
    }
    kept.push_back(std::move(r));
  }
  if (kept.empty()) {
    throw Error("no sample to export (" + std::to_string(result.rejected) + " rejected, " +
                    std::to_string(result.unreviewed) + " not reviewed)",
                in.string(), "review the samples first: flawforge review " + o.dataset);
  }
  const auto writers = WritersOfDataset(meta, in.string());
  fs::create_directories(out, ec);
  if (ec) {
    throw Error("cannot create the export folder: " + ec.message(), out.string(),
                "check permissions");
  }
  for (const auto& r : kept) {
    for (const auto& f : r.files) {
      const std::string bytes = ReadFile(in / f.path);
      if (Sha256Hex(bytes) != f.sha256) {
        throw Error("file does not match its checksum in the manifest", (in / f.path).string(),
                    "the dataset is damaged; regenerate it");
      }
      WriteFileAtomic(out / f.path, bytes);
      ++result.files;
    }
  }
  meta.count = static_cast<int64_t>(kept.size());
  FinalizeDataset(out, meta, kept, writers);
  result.kept = static_cast<int64_t>(kept.size());
  return result;
}

}  // namespace flawforge::pipeline
