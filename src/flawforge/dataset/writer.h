// Dataset writers: each lays the samples out the way one family of training
// tools reads them. A writer is one file plus one registration line:
//
//   FF_REGISTER_WRITER("mvtec", MakeMvtecWriter);
//
// (a new writer runs where a recipe names it in `writers:`; it joins the
// default set only by an edit of DefaultWriterNames(), which changes the
// output of every recipe without `writers:`).
//
// Per-sample files are written as each sample finishes (atomically, named by
// sample and patch index so that threads and shards never collide); aggregate
// files (COCO's annotations.json) are written once, from all records, sorted
// by sample index, when the dataset is finalised.
#pragma once

#include <filesystem>
#include <functional>
#include <memory>
#include <string>
#include <vector>

#include "flawforge/dataset/options.h"
#include "flawforge/dataset/record.h"
#include "flawforge/dataset/sample.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/registry.h"

namespace flawforge::dataset {

namespace fs = std::filesystem;

// What a writer sees of one sample.
class SampleView {
 public:
  SampleView(const Sample& the_sample, const cv::Mat& the_image_fixed,
             const cv::Mat& the_union_mask, const std::vector<PatchRecord>& patches)
      : sample(the_sample),
        image_fixed(the_image_fixed),
        union_mask(the_union_mask),
        patch_png_(patches.size()),
        mask_png_(patches.size()),
        layer_fixed_(the_sample.layers.size()),
        layer_bytes_(the_sample.layers.size()),
        layer_patch_bytes_(the_sample.layers.size(), std::vector<std::string>(patches.size())) {}

  const Sample& sample;
  // The image as it is written: 8/16-bit with the sample's encoding.
  const cv::Mat& image_fixed;
  // Union of instance masks, 0/255.
  const cv::Mat& union_mask;

  // PNG bytes of patch `i` of the image / of the union mask, encoded once and
  // shared by every writer (one sample is written by one thread).
  const std::string& PatchPng(size_t i, const cv::Rect& rect) const;
  const std::string& PatchMaskPng(size_t i, const cv::Rect& rect) const;
  // Encoded bytes (EXR or PNG, Layer::Extension) of layer `k` of the sample,
  // whole or of patch `i`, encoded once and shared by every writer.
  const std::string& LayerBytes(size_t k) const;
  const std::string& LayerPatchBytes(size_t k, size_t i, const cv::Rect& rect) const;

 private:
  // Layer k as it is encoded: float as is, or fixed-point with its encoding.
  const cv::Mat& LayerFixed(size_t k) const;

  mutable std::vector<std::string> patch_png_, mask_png_;
  mutable std::vector<cv::Mat> layer_fixed_;
  mutable std::vector<std::string> layer_bytes_;
  mutable std::vector<std::vector<std::string>> layer_patch_bytes_;
};

// Writes every layer of the sample beside one item of a writer's tree, in a
// parallel tree per layer: `prefix` + "layers/<name>/" + `item` + extension,
// e.g. "imagefolder/" + "layers/height/" + "train/NG/00000042_p003" + ".exr".
// `patch` is the patch's slot in the record (its rect `rect`), or -1 for the
// whole sample.
void WriteLayerFiles(const fs::path& root, const std::string& prefix, const std::string& item,
                     const SampleView& view, int patch, const cv::Rect& rect, SampleRecord* record);

// Writes already-encoded bytes under `root` and adds the file to `record`.
void WriteEncodedFile(const fs::path& root, const std::string& relative_path,
                      const std::string& bytes, SampleRecord* record);

// Writes one file under `root` (path relative to it) and adds it to `record`.
void WriteImageFile(const fs::path& root, const std::string& relative_path, const cv::Mat& image,
                    SampleRecord* record);
// Writes bytes under `root` atomically and returns the file's record.
FileRecord WriteBytesFile(const fs::path& root, const std::string& relative_path,
                          const std::string& bytes);

// "00000042": the file stem of a sample.
std::string SampleStem(int64_t index);
// "00000042_p003": the file stem of a patch.
std::string PatchStem(int64_t index, int patch);

class Writer {
 public:
  virtual ~Writer() = default;
  // The writer's name, which is also its output folder.
  virtual std::string name() const = 0;
  // Writes the per-sample files of one sample. Thread-safe (const).
  virtual void WriteSample(const fs::path& root, const SampleView& view,
                           SampleRecord* record) const = 0;
  // Whether the writer's items are patches, so that a dataset without patches
  // (patches.enabled: false) gives it nothing to write.
  virtual bool writes_patches() const { return false; }
  // Writes aggregate files from every record (sorted by index); appends them to `files`.
  virtual void Finalize(const fs::path& root, const std::vector<SampleRecord>& records,
                        std::vector<FileRecord>* files) const {
    (void)root, (void)records, (void)files;
  }
};

// Builds a writer from its item of `writers:` (empty for its defaults).
using WriterFactory = std::function<std::unique_ptr<Writer>(const recipe::Dict& section)>;
// Registers a writer (from a static initialiser, via FF_REGISTER_WRITER;
// `where` is that line). A name registered twice is an error at first use
// (util/registry.h).
bool RegisterWriter(const std::string& name, WriterFactory factory,
                    const RegistrationSite& where = {});
// Registered writer names, sorted.
std::vector<std::string> WriterNames();

// The writers that run when a recipe has no `writers:` section: coco,
// imagefolder and mvtec (sorted). A fixed list, not "every registered
// writer", so that adding a writer changes no existing recipe's output; a new
// writer runs where a recipe names it.
const std::vector<std::string>& DefaultWriterNames();

// The writers a recipe asks for, sorted: the keys of its `writers:` section
// (each must be registered, else flawforge::Error at the key naming the
// nearest writer), or DefaultWriterNames() when the section is absent.
std::vector<std::string> RecipeWriterNames(const recipe::Dict& root);

// The writers `names`, in that order, each with its options from the recipe's
// `writers:` item of that name (its defaults where there is none). Throws
// flawforge::Error for a name no writer is registered as.
std::vector<std::unique_ptr<Writer>> MakeWriters(const recipe::Dict& root,
                                                 const std::vector<std::string>& names);
// The writers the recipe asks for: MakeWriters(root, RecipeWriterNames(root)).
std::vector<std::unique_ptr<Writer>> MakeWriters(const recipe::Dict& root);

}  // namespace flawforge::dataset

#define FF_REGISTER_WRITER_CONCAT2(a, b) a##b
#define FF_REGISTER_WRITER_CONCAT(a, b) FF_REGISTER_WRITER_CONCAT2(a, b)
#define FF_REGISTER_WRITER(name, factory)                                                         \
  [[maybe_unused]] static const bool FF_REGISTER_WRITER_CONCAT(ff_writer_registered_, __LINE__) = \
      ::flawforge::dataset::RegisterWriter(name, factory, FF_REGISTRATION_SITE)
