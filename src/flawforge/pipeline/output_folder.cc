#include "flawforge/pipeline/output_folder.h"

#include <nlohmann/json.hpp>

#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::pipeline {
namespace fs = std::filesystem;

namespace {

fs::path MarkerPath(const fs::path& out) { return out / ".flawforge" / "unfinished.json"; }

}  // namespace

OutputFolder::OutputFolder(const fs::path& out, const std::string& command) : out_(out) {
  std::error_code ec;
  if (fs::exists(out, ec) && !fs::is_directory(out, ec)) {
    throw Error("the " + command + " output is a file, not a folder", out.string(),
                "choose a new or empty folder");
  }
  if (fs::exists(out, ec) && !fs::is_empty(out, ec)) {
    std::string unfinished;
    if (fs::exists(MarkerPath(out), ec)) {
      try {
        unfinished = nlohmann::json::parse(ReadFile(MarkerPath(out))).at("command");
      } catch (const std::exception&) {
        unfinished.clear();
      }
    }
    if (unfinished != command) {
      throw Error(unfinished.empty()
                      ? "the " + command + " output folder is not empty"
                      : "the " + command + " output folder holds an unfinished " + unfinished,
                  out.string(),
                  unfinished.empty() ? "choose a new or empty folder"
                                     : "rerun that " + unfinished + ", or choose another folder");
    }
    // Our own unfinished output: clear it and start over.
    for (const auto& entry : fs::directory_iterator(out, ec)) {
      if (entry.path().filename() == ".flawforge") continue;
      fs::remove_all(entry.path(), ec);
      if (ec) {
        throw Error("cannot clear the unfinished " + command + ": " + ec.message(),
                    entry.path().string(), "check permissions, or choose another folder");
      }
    }
    started_over_ = true;
    return;
  }
  fs::create_directories(out / ".flawforge", ec);
  if (ec) {
    throw Error("cannot create the " + command + " output folder: " + ec.message(), out.string(),
                "check permissions");
  }
  WriteFileAtomic(MarkerPath(out), nlohmann::json{{"command", command}}.dump() + "\n");
}

void OutputFolder::Done() {
  std::error_code ec;
  fs::remove(MarkerPath(out_), ec);
  if (ec) {
    throw Error("cannot remove the unfinished marker: " + ec.message(), MarkerPath(out_).string(),
                "check permissions");
  }
  fs::remove(out_ / ".flawforge", ec);  // only if empty
}

}  // namespace flawforge::pipeline
