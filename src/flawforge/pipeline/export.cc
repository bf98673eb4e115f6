#include "flawforge/pipeline/export.h"

#include <algorithm>
#include <filesystem>
#include <map>
#include <set>

#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/writer.h"
#include "flawforge/image/io.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/pipeline/output_folder.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/registry.h"

namespace flawforge::pipeline {
namespace fs = std::filesystem;

void ExportOptions::Check() const {
  FF_CHECK_OPTION(!dataset.empty(), "dataset", "give the dataset folder to export");
  FF_CHECK_OPTION(!output_dir.empty(), "output_dir", "give the new dataset's folder (-o)");
  FF_CHECK_OPTION(reviewed || !include_unreviewed, "include_unreviewed",
                  "--include-unreviewed goes with --reviewed");
  for (size_t i = 0; i < writers.size(); ++i) {
    FF_CHECK_OPTION(std::find(writers.begin(), writers.begin() + static_cast<long>(i),
                              writers[i]) == writers.begin() + static_cast<long>(i),
                    "writers", "name each layout once");
  }
}

namespace {

// The bytes of a sample's file, checked against the manifest's checksum.
std::string ReadChecked(const fs::path& root, const FileRecord& f) {
  std::string bytes = ReadFile(root / f.path);
  if (Sha256Hex(bytes) != f.sha256) {
    throw Error("file does not match its checksum in the manifest", (root / f.path).string(),
                "the dataset is damaged; regenerate it");
  }
  return bytes;
}

// A sample as its writers see it, read back from its full-size files: the
// image as written, the union of its instance masks, its extra layers.
// Writers read no more (dataset/writer.h: SampleView); `sample.image`, the
// linear image, stays empty.
struct StoredSample {
  dataset::Sample sample;
  cv::Mat image_fixed, union_mask;
};

StoredSample ReadStoredSample(const fs::path& root, const dataset::SampleRecord& r) {
  std::map<std::string, const FileRecord*> files;
  for (const auto& f : r.files) files[f.path] = &f;
  const auto read = [&](const std::string& path) {
    const auto it = path.empty() ? files.end() : files.find(path);
    if (it == files.end()) {
      throw Error("sample " + std::to_string(r.index) + " has no full-size " +
                      (path.empty() ? std::string("image") : "file " + path),
                  root.string(),
                  "a new layout is written from the full-size samples: generate the dataset "
                  "with them (the default), or export in the layouts it has (no --writers)");
    }
    return image::Decode(ReadChecked(root, *it->second), (root / path).string());
  };
  StoredSample s;
  s.image_fixed = read(r.image_path);
  if (s.image_fixed.cols != r.width || s.image_fixed.rows != r.height) {
    throw Error("the image's size differs from its record", (root / r.image_path).string(),
                "the dataset is damaged; regenerate it");
  }
  s.union_mask = cv::Mat::zeros(s.image_fixed.size(), CV_8UC1);
  for (size_t k = 0; k < r.defects.size(); ++k) {
    const std::string path = dataset::SampleMaskPath(r, k);
    const cv::Mat m = read(path);
    if (m.size() != s.image_fixed.size() || m.type() != CV_8UC1) {
      throw Error("a mask is not one 8-bit channel of the image's size", (root / path).string(),
                  "the dataset is damaged; regenerate it");
    }
    s.union_mask |= m;
  }
  s.sample.index = r.index;
  s.sample.pixel_size_um = r.pixel_size_um;
  s.sample.bit_depth = r.bit_depth;
  s.sample.source = r.source;
  s.sample.defects = r.defects;
  s.sample.params = r.params;
  for (const auto& [name, path] : r.layer_paths) {
    dataset::Layer layer;
    layer.name = name;
    layer.float_exr = fs::path(path).extension() == ".exr";
    (layer.float_exr ? layer.image : layer.written) = read(path);
    s.sample.layers.push_back(std::move(layer));
  }
  return s;
}

// The top folder of a dataset-relative path ("coco" of "coco/images/x.png").
std::string TopFolder(const std::string& path) { return path.substr(0, path.find('/')); }

}  // namespace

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
  // The dataset's layouts, and the new dataset's.
  WritersOfDataset(meta, in.string());  // fills meta.writers for an old manifest
  const std::vector<std::string> had = *meta.writers;
  const auto known = dataset::WriterNames();
  for (const auto& name : o.writers) {
    if (std::find(known.begin(), known.end(), name) == known.end()) {
      throw UnknownNameError("writer", name, known, "--writers");
    }
  }
  if (!o.writers.empty()) meta.writers = o.writers;
  const auto writers = WritersOfDataset(meta, "--writers");
  const std::set<std::string> old_set(had.begin(), had.end()),
      new_set(meta.writers->begin(), meta.writers->end());
  std::vector<const dataset::Writer*> fresh;
  std::set<std::string> dropped;
  for (const auto& w : writers) {
    if (!old_set.count(w->name())) {
      fresh.push_back(w.get());
      result.new_writers.push_back(w->name());
    }
  }
  for (const auto& name : had) {
    if (!new_set.count(name)) dropped.insert(name);
  }
  OutputFolder folder(out, "export");
  if (folder.started_over()) {
    FF_LOG(Info) << "export: starting the unfinished export in " << out.string() << " over";
  }
  for (auto& r : kept) {
    std::vector<FileRecord> files;
    for (const auto& f : r.files) {
      if (dropped.count(TopFolder(f.path))) continue;
      WriteFileAtomic(out / f.path, ReadChecked(in, f));
      files.push_back(f);
    }
    r.files = std::move(files);  // the samples' own files are never dropped
    if (!fresh.empty()) {
      const StoredSample s = ReadStoredSample(in, r);
      const dataset::SampleView view(s.sample, s.image_fixed, s.union_mask, r.patches);
      for (const dataset::Writer* w : fresh) w->WriteSample(out, view, &r);
      std::sort(r.files.begin(), r.files.end(),
                [](const FileRecord& a, const FileRecord& b) { return a.path < b.path; });
    }
    result.files += static_cast<int64_t>(r.files.size());
  }
  meta.count = static_cast<int64_t>(kept.size());
  FinalizeDataset(out, meta, kept, writers);
  folder.Done();
  for (const auto& name : result.new_writers) {
    const bool any = fs::exists(out / name, ec) && !fs::is_empty(out / name, ec);
    if (!any) {
      FF_LOG(Warning) << "export: the new layout '" << name
                      << "' holds no file (a layout of patches, in a dataset without patches, "
                         "writes none)";
    }
  }
  result.kept = static_cast<int64_t>(kept.size());
  return result;
}

}  // namespace flawforge::pipeline
