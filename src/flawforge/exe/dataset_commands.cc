#include <cstdio>
#include <filesystem>
#include <iostream>

#include "flawforge/cluster/mpi_generate.h"
#include "flawforge/exe/commands.h"
#include "flawforge/pipeline/export.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/pipeline/info.h"
#include "flawforge/pipeline/info_html.h"
#include "flawforge/util/error.h"
#include "flawforge/util/log.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::exe {
namespace {

// Parses "k/n".
void ParseShard(const std::string& text, int* index, int* count) {
  const auto slash = text.find('/');
  try {
    if (slash == std::string::npos) throw std::invalid_argument("no slash");
    size_t used = 0;
    *index = std::stoi(text.substr(0, slash), &used);
    if (used != slash) throw std::invalid_argument("junk");
    *count = std::stoi(text.substr(slash + 1), &used);
    if (used != text.size() - slash - 1) throw std::invalid_argument("junk");
  } catch (const std::exception&) {
    throw Error("--shard must be k/n, e.g. 0/4, got '" + text + "'", {},
                "write --shard k/n with 0 <= k < n");
  }
}

// What a finished generate prints; `ranks` > 1 for a run over MPI.
void PrintGenerated(const pipeline::GenerateOptions& opts, const pipeline::GenerateResult& r,
                    int ranks) {
  if (r.already_complete) {
    std::printf("%s is already complete (%lld samples); nothing to do\n", opts.output_dir.c_str(),
                static_cast<long long>(r.total));
    return;
  }
  std::printf("wrote %lld sample(s) to %s", static_cast<long long>(r.generated),
              opts.output_dir.c_str());
  if (ranks > 1) std::printf(" with %d MPI ranks", ranks);
  if (r.reused) std::printf(" (%lld were already done)", static_cast<long long>(r.reused));
  std::printf("\nsee what it holds: flawforge info %s\n", opts.output_dir.c_str());
}

// generate under mpirun or srun --mpi: MPI lives for this call. Every rank
// fails with the same error; rank 0 alone prints it (and the result), the
// others end with its exit status in silence, so that it shows once.
void RunGenerateOverMpi(pipeline::GenerateOptions opts) {
  const cluster::Mpi mpi;
  if (mpi.rank() != 0) opts.progress = false;
  pipeline::GenerateResult r;
  try {
    r = cluster::RunGenerateMpi(opts, mpi);
  } catch (const Error&) {
    if (mpi.rank() != 0) throw CLI::RuntimeError(2);
    throw;
  } catch (const InternalError&) {
    if (mpi.rank() != 0) throw CLI::RuntimeError(1);
    throw;
  }
  if (mpi.rank() == 0) PrintGenerated(opts, r, mpi.size());
}

}  // namespace

void AddGenerateCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("generate", "Generate a synthetic defect dataset from a recipe");
  auto opts = std::make_shared<pipeline::GenerateOptions>();
  auto shard = std::make_shared<std::string>();
  auto count = std::make_shared<int64_t>(0);
  auto seed = std::make_shared<int64_t>(-1);
  cmd->add_option("recipe", opts->recipe_path, "Recipe file (YAML)")->required();
  cmd->add_option("-o,--output", opts->output_dir,
                  "Output folder (new or empty, or the one to resume)")
      ->required();
  cmd->add_option("--count", *count, "Number of samples (overrides the recipe's count)");
  cmd->add_option("--seed", *seed, "Random seed (overrides the recipe's seed)");
  cmd->add_option("--threads", opts->threads, "Worker threads (default: all cores)");
  cmd->add_option("--shard", *shard, "Make only shard k of n (k/n); join shards with merge");
  cmd->add_flag("--resume", opts->resume, "Continue an interrupted run in the output folder");
  cmd->add_flag(
      "--no-progress", [opts](int64_t) { opts->progress = false; }, "Hide the progress bar");
  cmd->callback([opts, shard, count, seed, cmd] {
    if (cmd->count("--count")) opts->count = *count;
    if (cmd->count("--seed")) {
      if (*seed < 0) throw Error("--seed must be >= 0", {}, "use a non-negative integer");
      opts->seed = static_cast<uint64_t>(*seed);
    }
    if (!shard->empty()) ParseShard(*shard, &opts->shard_index, &opts->shard_count);
    if (GetLogLevel() >= LogLevel::kWarning) opts->progress = false;  // --quiet
    if (cluster::LaunchedByMpi()) {
      RunGenerateOverMpi(*opts);
      return;
    }
    cluster::CheckNotUnconnectedTasks();
    PrintGenerated(*opts, pipeline::RunGenerate(*opts), 1);
  });
}

void AddMergeCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("merge", "Merge the shard folders of one run into one dataset");
  auto shards = std::make_shared<std::vector<std::string>>();
  auto out = std::make_shared<std::string>();
  cmd->add_option("shards", *shards, "Shard folders (made with generate --shard k/n)")->required();
  cmd->add_option("-o,--output", *out, "Output folder (new or empty)")->required();
  cmd->callback([shards, out] {
    const auto r = pipeline::RunMerge(*shards, *out);
    std::printf("merged %lld sample(s), %lld file(s) into %s\n", static_cast<long long>(r.samples),
                static_cast<long long>(r.files), out->c_str());
  });
}

void AddExportCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "export",
      "Write a new dataset of a dataset's samples (--reviewed: those accepted in review)");
  auto o = std::make_shared<pipeline::ExportOptions>();
  cmd->add_option("dataset", o->dataset, "Dataset folder")->required();
  cmd->add_option("-o,--output", o->output_dir, "New dataset folder (new or empty)")->required();
  auto* reviewed = cmd->add_flag("--reviewed", o->reviewed,
                                 "Keep the defect samples accepted in flawforge review (and every "
                                 "defect-free sample)");
  cmd->add_flag("--include-unreviewed", o->include_unreviewed,
                "With --reviewed, keep defect samples nobody decided on too");
  cmd->add_option("--writers", o->writers,
                  "Layouts of the new dataset, comma-separated (coco, imagefolder, mvtec); "
                  "default: the dataset's own. A new one is written from the full-size samples")
      ->delimiter(',');
  cmd->callback([o, reviewed] {
    o->reviewed = reviewed->count() > 0;
    const auto r = pipeline::RunExport(*o);
    std::printf("exported %lld sample(s), %lld file(s) to %s", static_cast<long long>(r.kept),
                static_cast<long long>(r.files), o->output_dir.c_str());
    for (size_t i = 0; i < r.new_writers.size(); ++i) {
      std::printf("%s%s", i == 0 ? "; new layouts: " : ", ", r.new_writers[i].c_str());
    }
    if (o->reviewed) {
      std::printf(" (left out: %lld rejected, %lld not reviewed)",
                  static_cast<long long>(r.rejected), static_cast<long long>(r.unreviewed));
    }
    std::printf("\n");
  });
}

void AddValidateCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand("validate", "Check a recipe without generating anything");
  auto path = std::make_shared<std::string>();
  cmd->add_option("recipe", *path, "Recipe file (YAML)")->required();
  cmd->callback([path] {
    const pipeline::Plan plan = pipeline::BuildPlan(recipe::LoadRecipe(*path));
    const auto& r = plan.recipe;
    std::string writers;
    for (const auto& w : plan.writers) writers += (writers.empty() ? "" : ", ") + w->name();
    const std::string about = plan.generator->Describe();
    const std::string input = about.empty() ? std::string() : ", " + about;
    std::printf("%s is valid: generator %s, %lld samples, seed %llu%s, writers: %s\n",
                path->c_str(), r.generator.c_str(), static_cast<long long>(r.count),
                static_cast<unsigned long long>(r.seed), input.c_str(),
                writers.empty() ? "none" : writers.c_str());
  });
}

void AddInfoCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "info", "Show what a dataset holds (counts per class, type, depth bin; --html: a page)");
  auto path = std::make_shared<std::string>();
  auto json = std::make_shared<bool>(false);
  auto html = std::make_shared<bool>(false);
  auto html_path = std::make_shared<std::string>();
  auto opts = std::make_shared<pipeline::InfoHtmlOptions>();
  cmd->add_option("dataset", *path, "Dataset folder")->required();
  cmd->add_flag("--json", *json, "Print JSON");
  cmd->add_flag("--html", *html,
                "Also write a self-contained page (DATASET/info.html): samples with their "
                "defects outlined, crops per type, histograms, class balance");
  cmd->add_option("--html-file", *html_path, "Write the page here instead (implies --html)");
  cmd->add_option("--real", opts->real,
                  "Real defect photos with masks (<type>/ folders, MVTec AD or a .txt list) "
                  "to show beside the synthetic ones (implies --html)");
  cmd->add_option("--samples", opts->contact_samples,
                  "Samples on the page's contact sheet (default 24)");
  cmd->add_option("--crops", opts->crops_per_type, "Crops per defect type (default 8)");
  cmd->callback([path, json, html, html_path, opts] {
    const auto info = pipeline::ReadDatasetInfo(*path);
    if (*json) {
      std::cout << pipeline::InfoToJson(info).dump(2) << "\n";
    } else {
      std::cout << pipeline::FormatInfo(info);
    }
    if (!*html && html_path->empty() && opts->real.empty()) return;
    const std::string out =
        html_path->empty() ? (std::filesystem::path(*path) / "info.html").string() : *html_path;
    const auto r = pipeline::WriteInfoHtml(*path, out, *opts);
    for (const auto& type : r.real_only_types) {
      FF_LOG(Warning) << "real defect type '" << type
                      << "' matches no defect type of the dataset (shown alone on the page)";
    }
    // With --json, stdout stays JSON: the note goes to stderr.
    std::fprintf(*json ? stderr : stdout,
                 "wrote %s (%lld KiB: %d samples, %d synthetic and %d real defect crops)\n",
                 r.path.c_str(), static_cast<long long>(r.bytes / 1024), r.thumbnails,
                 r.synthetic_crops, r.real_crops);
  });
}

}  // namespace flawforge::exe
