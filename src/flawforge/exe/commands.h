// The subcommands of the flawforge executable. Each RunX parses its
// arguments, then calls the library function that tests call directly.
#pragma once

#include <CLI/CLI.hpp>

namespace flawforge::exe {

// Sets `field` to a preset's `value` unless the user gave its flag.
template <typename T>
void PresetUnlessGiven(const CLI::Option* flag, T& field, const T& value) {
  if (flag->count() == 0) field = value;
}

// Adds a subcommand to `app`; `run` is set to the function to call after parsing.
void AddGenerateCommand(CLI::App& app);
void AddMergeCommand(CLI::App& app);
void AddValidateCommand(CLI::App& app);
void AddInfoCommand(CLI::App& app);
void AddPsCommand(CLI::App& app);
void AddRenderCommand(CLI::App& app);
void AddTrainCommand(CLI::App& app);
void AddEvaluateCommand(CLI::App& app);
void AddTstrCommand(CLI::App& app);
void AddPretrainCommand(CLI::App& app);
void AddPodCommand(CLI::App& app);
void AddMetricsCommand(CLI::App& app);
void AddFitTexturesCommand(CLI::App& app);
void AddTextureMaterialCommand(CLI::App& app);
void AddCompareOpticsCommand(CLI::App& app);
void AddDesignOpticsCommand(CLI::App& app);
void AddFitBrdfCommand(CLI::App& app);
void AddFitMaterialCommand(CLI::App& app);
void AddFitDefectsCommand(CLI::App& app);
void AddTrainGeneratorCommand(CLI::App& app);
void AddReviewCommand(CLI::App& app);
void AddExportCommand(CLI::App& app);
void AddDefectQualityCommand(CLI::App& app);

}  // namespace flawforge::exe
