// `flawforge train`, `evaluate`, `tstr` and `pretrain`: the judge's classifier (paper §5)
// and its self-supervised backbone; `pod`: its probability of detection.
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <memory>
#include <string>
#include <vector>

#include "flawforge/exe/commands.h"
#include "flawforge/learn/pretrain.h"
#include "flawforge/learn/train.h"
#include "flawforge/pipeline/pod.h"
#include "flawforge/util/error.h"

namespace flawforge::exe {
namespace {

// The training flags shared by train and tstr. Returns a function that, after
// parsing, applies --preset to the flags the user did not give.
std::function<void()> AddTrainFlags(CLI::App* cmd, learn::TrainOptions* o) {
  auto preset = std::make_shared<std::string>();
  auto rule = std::make_shared<std::string>();
  auto seed = std::make_shared<int64_t>(0);
  auto tiles = std::make_shared<std::string>();
  auto* arch = cmd->add_option(
      "--arch", o->arch,
      "Classifier: mobilenet_v2, resnet_small (a small ResNet for CPUs) or resnet18");
  auto* width =
      cmd->add_option("--width", o->width, "Width multiplier (mobilenet_v2, resnet_small)");
  auto* input = cmd->add_option("--input-size", o->input_size, "Input side in pixels");
  cmd->add_option("--channels", o->channels, "Input channels: 1, 3, or 0 = from the images");
  auto* epochs = cmd->add_option("--epochs", o->epochs, "Epochs (at most, with early stopping)");
  auto* batch = cmd->add_option("--batch", o->batch_size, "Batch size");
  auto* lr = cmd->add_option("--lr", o->lr, "Peak learning rate (0: adamw 1e-3, sgd 0.05)");
  cmd->add_option("--optimizer", o->optimizer, "adamw or sgd (momentum 0.9)");
  cmd->add_option("--weight-decay", o->weight_decay, "Weight decay");
  cmd->add_option("--warmup-epochs", o->warmup_epochs, "Linear warm-up before the cosine decay");
  cmd->add_option("--seed", *seed, "Seed of weights, sampling, augmentation, validation split");
  cmd->add_option("--threads", o->threads,
                  "Threads (default: all cores; results repeat for one thread count)");
  cmd->add_option("--balance", o->balance, "Class imbalance: sampler, loss or none");
  cmd->add_option("--augment", o->augment, "flip_rot, flip or none");
  auto* shift =
      cmd->add_option("--shift", o->shift,
                      "With --tiles: move training tiles by up to this fraction of their side "
                      "(labels kept by the masks); 0 = fixed grid");
  auto* jitter = cmd->add_option("--jitter", o->jitter,
                                 "Brightness / contrast jitter of training draws, 0..1");
  cmd->add_option("--normal-map", o->normal_map,
                  "Images are normal maps (vector-aware flips): auto, yes, no");
  cmd->add_option("--val-fraction", o->val_fraction,
                  "Share of each class held out for validation when there is no val split");
  auto* select =
      cmd->add_option("--select", o->select,
                      "Weights kept: val_loss (lowest validation loss, early stopping) or last");
  cmd->add_option("--patience", o->patience, "Early stopping patience in epochs (0: off)");
  cmd->add_option(
      "--precise-bn", o->precise_bn_batches,
      "Batch-norm statistics recomputed on N training batches after each epoch (0: off)");
  cmd->add_option("--threshold-rule", *rule,
                  "Threshold on validation: max_f1, target_tpr:0.9, target_fpr:0.05 or fixed:0.5");
  cmd->add_option("--cache-mb", o->cache_mb, "Memory for decoded training images, MiB");
  auto* epoch_items = cmd->add_option(
      "--epoch-items", o->epoch_items,
      "Training draws per epoch (0: the training set's size; bounds --tiles epochs)");
  cmd->add_option("--max-epochs-this-run", o->max_epochs_this_run,
                  "Stop after this many epochs (checkpointed; continue with --resume)");
  auto* normalize = cmd->add_option(
      "--normalize", o->normalize,
      "dataset (a fixed mean and std) or image (each image by its own mean and std)");
  cmd->add_option("--preset", *preset,
                  "cpu (the CPU judge: resnet_small on 96-px tiles, each image normalised; "
                  "docs/judge.md), fast (128 px, width 0.5, 15 epochs) or paper (200 px)");
  auto* tiles_opt =
      cmd->add_option("--tiles", *tiles,
                      "SIZE[:STRIDE]: cut images into tiles at their own resolution (input size = "
                      "SIZE unless --input-size); an image's score is the max over its tiles");
  cmd->add_option("--backbone", o->backbone,
                  "Initialise the feature layers from a folder written by flawforge pretrain");
  return [=] {
    if (*seed < 0) throw Error("--seed must be >= 0", {}, "use a non-negative integer");
    o->seed = static_cast<uint64_t>(*seed);
    if (!rule->empty()) o->threshold_rule = learn::ParseThresholdRule(*rule);
    if (!tiles->empty()) o->tiles = learn::ParseTiles(*tiles);
    if (!preset->empty()) {
      const learn::TrainOptions p = learn::ApplyPreset(*preset, *o);
      PresetUnlessGiven(width, o->width, p.width);
      PresetUnlessGiven(input, o->input_size, p.input_size);
      PresetUnlessGiven(epochs, o->epochs, p.epochs);
      PresetUnlessGiven(batch, o->batch_size, p.batch_size);
      PresetUnlessGiven(arch, o->arch, p.arch);
      PresetUnlessGiven(lr, o->lr, p.lr);
      PresetUnlessGiven(shift, o->shift, p.shift);
      PresetUnlessGiven(jitter, o->jitter, p.jitter);
      PresetUnlessGiven(select, o->select, p.select);
      PresetUnlessGiven(normalize, o->normalize, p.normalize);
      PresetUnlessGiven(epoch_items, o->epoch_items, p.epoch_items);
      PresetUnlessGiven(tiles_opt, o->tiles, p.tiles);
      // A moved tile needs tiles: --tiles none turns the preset's shift off too.
      if (!o->tiles.enabled() && !shift->count()) o->shift = 0.0;
    }
    // Tiles are seen at their own resolution unless the user says otherwise.
    if (o->tiles.enabled() && !input->count()) o->input_size = o->tiles.size;
  };
}

void PrintWarnings(const std::vector<std::string>& warnings) {
  for (const auto& w : warnings) std::fprintf(stderr, "warning: %s\n", w.c_str());
}

void PrintTrainResult(const learn::TrainResult& r, const std::string& dir) {
  if (!r.finished) {
    std::printf("stopped after epoch %zu; continue with: flawforge train ... -o %s --resume\n",
                r.history.size(), dir.c_str());
    return;
  }
  std::printf(
      "trained on %lld item(s), best epoch %d of %zu, validation AUROC %.4f, threshold %.4f\n",
      static_cast<long long>(r.train_items), r.best_epoch, r.history.size(), r.val_auroc,
      r.threshold);
  std::printf("model in %s (model.json, weights.pt, TorchScript model.pt)\n", dir.c_str());
}

void PrintEvaluateResult(const learn::EvaluateResult& r, const std::string& dir) {
  const auto& c = r.report.confusion;
  std::printf(
      "TP %lld  FN %lld  FP %lld  TN %lld  TPR %.3f  FPR %.3f  precision %.3f  AUROC %.4f\n",
      static_cast<long long>(c.tp), static_cast<long long>(c.fn), static_cast<long long>(c.fp),
      static_cast<long long>(c.tn), c.tpr(), c.fpr(), c.precision(), r.report.auroc);
  for (const auto& t : r.report.by_type) {
    std::printf("  %-16s %4lld NG  TPR %.3f  AUROC %.4f (against %lld OK)\n", t.type.c_str(),
                static_cast<long long>(t.ng), t.tpr(), t.auroc, static_cast<long long>(t.ok));
  }
  std::printf("wrote %s/metrics.json and %s/report.html\n", dir.c_str(), dir.c_str());
}

}  // namespace

void AddTrainCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("train", "Train an OK/NG classifier (MobileNetV2 or ResNet-18)");
  auto o = std::make_shared<learn::TrainOptions>();
  cmd->add_option("dataset", o->dataset,
                  "Dataset: ImageFolder (OK/, NG/), MVTec AD folder, or flawforge dataset")
      ->required();
  cmd->add_option("-o,--output", o->output_dir, "Model folder")->required();
  cmd->add_flag("--resume", o->resume, "Continue from the model folder's checkpoint");
  auto finish = AddTrainFlags(cmd, o.get());
  cmd->callback([o, finish] {
    finish();
    const learn::TrainResult r = learn::Train(*o);
    PrintTrainResult(r, o->output_dir);
    PrintWarnings(r.warnings);
  });
}

void AddEvaluateCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "evaluate",
      "Test a trained classifier: metrics.json (confusion, TPR/FPR, ROC, TPR per "
      "depth bin) and report.html");
  auto o = std::make_shared<learn::EvaluateOptions>();
  cmd->add_option("model", o->model_dir, "Model folder written by flawforge train")->required();
  cmd->add_option("dataset", o->dataset, "Test dataset (its test split if it has one)")->required();
  cmd->add_option("-o,--output", o->output_dir, "Output folder")->required();
  cmd->add_option("--threshold-rule", o->threshold_rule,
                  "max_f1, target_tpr:0.9 or target_fpr:0.05 (on the model's validation scores, "
                  "or on --calibrate's photos), fixed:0.5; default: the model's threshold");
  cmd->add_option("--calibrate", o->calibrate,
                  "Good photos (folder or quoted glob), kept out of training and testing, to set "
                  "the threshold on (default rule target_fpr:0.05)");
  cmd->add_option("--normal-map", o->normal_map, "auto, yes or no");
  cmd->add_option("--tiles", o->tiles,
                  "SIZE[:STRIDE] or none; default: as the model was trained (model.json)");
  cmd->add_option("--depth-bins", o->depth_edges_um,
                  "Depth-bin edges in um for TPR per bin (default: the dataset's)")
      ->delimiter(',');
  cmd->add_option("--threads", o->threads, "Threads (default: all cores)");
  cmd->add_option("--batch", o->batch_size, "Batch size");
  cmd->add_option("--gallery", o->gallery_per_outcome, "Report patches per outcome");
  cmd->callback([o] {
    const learn::EvaluateResult r = learn::Evaluate(*o);
    PrintEvaluateResult(r, o->output_dir);
    PrintWarnings(r.warnings);
  });
}

void AddTstrCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "tstr", "Train on synthetic, test on real (or --protocol trts: the reverse)");
  auto o = std::make_shared<learn::TstrOptions>();
  cmd->add_option("--synthetic", o->synthetic, "Synthetic dataset")->required();
  cmd->add_option("--real", o->real, "Real dataset (ImageFolder OK/NG or MVTec layout)")
      ->required();
  cmd->add_option("-o,--output", o->output_dir, "Output folder (model/, metrics.json, report.html)")
      ->required();
  cmd->add_option("--protocol", o->protocol, "tstr or trts");
  cmd->add_option("--calibrate", o->calibrate,
                  "Good photos (folder or quoted glob), kept out of training and testing, to set "
                  "the test's threshold on instead of the synthetic validation split");
  cmd->add_option("--calibrate-rule", o->calibrate_rule,
                  "The rule applied to --calibrate's scores: target_fpr:0.05 (default) or "
                  "fixed:VALUE");
  auto finish = AddTrainFlags(cmd, &o->train);
  cmd->callback([o, finish] {
    finish();
    const learn::TstrResult r = learn::RunTstr(*o);
    PrintTrainResult(r.train, o->output_dir + "/model");
    if (r.train.finished) PrintEvaluateResult(r.evaluate, o->output_dir);
    PrintWarnings(r.train.warnings);
  });
}

void AddPretrainCommand(CLI::App& app) {
  auto* cmd =
      app.add_subcommand("pretrain",
                         "Self-supervised pretraining of the classifier's backbone on good images "
                         "(predict where random local corruptions were painted in)");
  auto o = std::make_shared<learn::PretrainOptions>();
  auto preset = std::make_shared<std::string>();
  auto seed = std::make_shared<int64_t>(0);
  cmd->add_option("images", o->images, "Folder (recursive) or quoted glob of good images")
      ->required();
  cmd->add_option("-o,--output", o->output_dir, "Backbone folder")->required();
  auto* arch = cmd->add_option("--arch", o->arch,
                               "Backbone: mobilenet_v2, resnet_small or resnet18 (as train's)");
  auto* width =
      cmd->add_option("--width", o->width, "Width multiplier (mobilenet_v2, resnet_small)");
  auto* normalize =
      cmd->add_option("--normalize", o->normalize,
                      "dataset or image (as train's: each image by its own mean and std)");
  auto* input = cmd->add_option("--input-size", o->input_size, "Input side in pixels");
  cmd->add_option("--channels", o->channels, "Input channels: 1, 3, or 0 = from the images");
  auto* epochs = cmd->add_option("--epochs", o->epochs, "Passes over the images");
  cmd->add_option("--batch", o->batch_size, "Views per step");
  cmd->add_option("--lr", o->lr, "Peak AdamW learning rate");
  auto* tiles =
      cmd->add_option("--tiles", o->tile_size,
                      "Train on random SIZE x SIZE crops at the images' resolution (0: whole-image "
                      "crops resized)");
  cmd->add_option("--clean-fraction", o->clean_fraction, "Share of views left uncorrupted");
  cmd->add_option("--seed", *seed, "Seed of weights, crops and corruptions");
  cmd->add_option("--threads", o->threads,
                  "Threads (default: all cores; results repeat for one thread count)");
  cmd->add_option("--cache-mb", o->cache_mb, "Memory for decoded images, MiB");
  cmd->add_option("--preset", *preset,
                  "cpu (for train --preset cpu: resnet_small, 96-px tiles, each image "
                  "normalised; 40 epochs) or fast (128 px, width 0.5, 40 epochs)");
  cmd->callback([=] {
    if (*seed < 0) throw Error("--seed must be >= 0", {}, "use a non-negative integer");
    o->seed = static_cast<uint64_t>(*seed);
    if (!preset->empty()) {
      const learn::PretrainOptions p = learn::ApplyPretrainPreset(*preset, *o);
      PresetUnlessGiven(width, o->width, p.width);
      PresetUnlessGiven(input, o->input_size, p.input_size);
      PresetUnlessGiven(epochs, o->epochs, p.epochs);
      PresetUnlessGiven(arch, o->arch, p.arch);
      PresetUnlessGiven(normalize, o->normalize, p.normalize);
      PresetUnlessGiven(tiles, o->tile_size, p.tile_size);
    }
    const learn::PretrainResult r = learn::Pretrain(*o);
    const learn::PretrainEpoch& last = r.history.back();
    std::printf(
        "pretrained on %lld image(s) in %.0f s (%.1f views/s): final loss %.4f, image accuracy "
        "%.3f\n",
        static_cast<long long>(r.images), r.seconds, r.views_per_second, last.loss,
        last.image_accuracy);
    std::printf("backbone in %s (backbone.json, weights.pt); use it with train --backbone %s\n",
                o->output_dir.c_str(), o->output_dir.c_str());
  });
}

void AddPodCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "pod",
      "Probability of detection (MIL-HDBK-1823A hit/miss): defects of a recipe scored by a "
      "trained model; a50, a90 and a90/95 per defect type in pod.json and report.html");
  auto o = std::make_shared<pipeline::PodRunOptions>();
  auto model = std::make_shared<std::string>();
  auto tiles = std::make_shared<std::string>();
  auto link = std::make_shared<std::string>("logit");
  auto threads = std::make_shared<int>(0);
  auto seed = std::make_shared<int64_t>(-1);
  auto count = std::make_shared<int64_t>(0);
  cmd->add_option("model", *model, "Model folder written by flawforge train")->required();
  cmd->add_option("--recipe", o->recipe_path, "Recipe whose defects are inspected")->required();
  cmd->add_option("-o,--output", o->output_dir, "Output folder (pod.json, report.html, samples/)")
      ->required();
  cmd->add_option("--sweep", o->sweep,
                  "depth_um=START:STOP:COUNT: COUNT depths from START to STOP um given to every "
                  "defect of the recipe (default: the recipe's own distributions)");
  cmd->add_option("--per-value", o->per_level, "Samples per sweep value");
  cmd->add_option("--count", *count, "Samples without --sweep (default: the recipe's count)");
  cmd->add_option("--seed", *seed, "Override of the recipe's seed");
  cmd->add_option("--size", o->size, "Defect size: depth (max depth, um) or area (mm2)");
  cmd->add_option("--link", *link,
                  "logit (log-logistic POD, the handbook's default) or probit (log-normal)");
  cmd->add_option("--confidence", o->fit.confidence, "Confidence of the a90 bound (0.95: a90/95)");
  cmd->add_option("--bound", o->fit.bound,
                  "lr_bootstrap (likelihood ratio, bootstrap-calibrated) or lr (chi-square)");
  cmd->add_option("--bootstrap", o->fit.bootstrap_samples, "Bootstrap data sets (lr_bootstrap)");
  cmd->add_option("--tiles", *tiles,
                  "Scoring tiles SIZE[:STRIDE] or none; default: as the model was trained");
  cmd->add_option("--threads", *threads, "Threads (default: all cores)");
  cmd->callback([=] {
    o->fit.link = metrics::ParsePodLink(*link);
    if (*seed >= 0) o->seed = static_cast<uint64_t>(*seed);
    if (*count > 0) o->count = *count;
    o->model_name = std::filesystem::path(*model).filename().string();
    o->threads = *threads;
    const double threshold = learn::ModelThreshold(*model);
    const pipeline::PodRunResult r =
        pipeline::RunPod(*o, threshold, [&](const std::vector<std::string>& paths) {
          std::vector<learn::Item> items;
          for (const auto& p : paths) {
            learn::Item it;
            it.path = p;
            it.name = std::filesystem::path(p).filename().string();
            items.push_back(std::move(it));
          }
          return learn::ScoreImages(*model, items, *tiles, *threads);
        });
    std::printf("%lld sample(s) scored at threshold %.4f; %lld defect-free, %lld flagged\n",
                static_cast<long long>(r.samples), r.threshold,
                static_cast<long long>(r.defect_free), static_cast<long long>(r.false_calls));
    for (const auto& t : r.types) {
      const auto& f = t.fit;
      std::printf("  %-14s %4lld points  %-14s a50 %.4g  a90 %.4g  a90/95 %.4g\n", t.type.c_str(),
                  static_cast<long long>(f.points), metrics::PodStatusName(f.status), f.a50, f.a90,
                  f.a90_95);
    }
    std::printf("wrote %s/pod.json and %s/report.html\n", o->output_dir.c_str(),
                o->output_dir.c_str());
    PrintWarnings(r.warnings);
  });
}

}  // namespace flawforge::exe
