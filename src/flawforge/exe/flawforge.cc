// flawforge: synthetic defect images for visual-inspection AI.
//
// Exit codes: 0 success, 2 user error (bad recipe, input, arguments), 1 internal error.
#include <algorithm>
#include <cstdio>
#include <exception>
#include <string>
#include <vector>

#include "flawforge/exe/commands.h"
#include "flawforge/util/error.h"
#include "flawforge/util/huge_pages.h"
#include "flawforge/util/log.h"
#include "flawforge/util/registry.h"
#include "flawforge/version.h"

int main(int argc, char** argv) {
  flawforge::KeepFreedMemoryForReuse();
  CLI::App app{"flawforge " FLAWFORGE_VERSION
               ": synthetic images of defective parts for visual-inspection AI"};
  app.require_subcommand(1);
  app.set_version_flag("--version", FLAWFORGE_VERSION);
  // Applied as soon as they are parsed, before a subcommand runs.
  app.add_flag_callback(
         "-q,--quiet", [] { flawforge::SetLogLevel(flawforge::LogLevel::kWarning); },
         "Print only warnings and errors")
      ->trigger_on_parse();
  app.add_flag_callback(
         "-v,--verbose", [] { flawforge::SetLogLevel(flawforge::LogLevel::kDebug); },
         "Print debug messages")
      ->trigger_on_parse();
  app.fallthrough();
  flawforge::exe::AddGenerateCommand(app);
  flawforge::exe::AddMergeCommand(app);
  flawforge::exe::AddValidateCommand(app);
  flawforge::exe::AddInfoCommand(app);
  flawforge::exe::AddPsCommand(app);
  flawforge::exe::AddRenderCommand(app);
  flawforge::exe::AddTrainCommand(app);
  flawforge::exe::AddEvaluateCommand(app);
  flawforge::exe::AddTstrCommand(app);
  flawforge::exe::AddPretrainCommand(app);
  flawforge::exe::AddPodCommand(app);
  flawforge::exe::AddMetricsCommand(app);
  flawforge::exe::AddFitTexturesCommand(app);
  flawforge::exe::AddTextureMaterialCommand(app);
  flawforge::exe::AddCompareOpticsCommand(app);
  flawforge::exe::AddDesignOpticsCommand(app);
  flawforge::exe::AddFitBrdfCommand(app);
  flawforge::exe::AddFitMaterialCommand(app);
  flawforge::exe::AddFitDefectsCommand(app);
  flawforge::exe::AddTrainGeneratorCommand(app);
  flawforge::exe::AddReviewCommand(app);
  flawforge::exe::AddExportCommand(app);
  flawforge::exe::AddDefectQualityCommand(app);
  // A first word that names no command: say which, and the nearest command
  // (CLI11 alone reports only that a subcommand is required).
  std::vector<std::string> commands;
  for (const CLI::App* sub : app.get_subcommands([](CLI::App*) { return true; })) {
    commands.push_back(sub->get_name());
  }
  for (int i = 1; i < argc; ++i) {
    const std::string word = argv[i];
    if (word.empty() || word[0] == '-') continue;
    if (std::find(commands.begin(), commands.end(), word) == commands.end()) {
      const flawforge::Error e =
          flawforge::UnknownNameError("command", word, commands, "the command line", "");
      std::fprintf(stderr, "%s\n", e.Format().c_str());
      return 2;
    }
    break;
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::RuntimeError& e) {
    return e.get_exit_code();  // a command that printed its outcome already
  } catch (const CLI::ParseError& e) {
    app.exit(e);
    return 2;
  } catch (const flawforge::Error& e) {
    std::fprintf(stderr, "%s\n", e.Format().c_str());
    return 2;
  } catch (const flawforge::InternalError& e) {
    std::fprintf(stderr, "internal error (please report it): %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "internal error (please report it): %s\n", e.what());
    return 1;
  }
  return 0;
}
