// The output folder of a command that builds a dataset from finished ones
// (merge, export): new or empty, or left unfinished by the same command (a
// kill, a full disk), which the command then starts over. Rerunning the
// command is how a killed merge or export continues.
//
// The marker .flawforge/unfinished.json (naming the command) is written before
// anything else and removed once the manifest is in place, so a folder without
// it holds either nothing of ours or a finished dataset; a folder with it holds
// no manifest a reader could take for a finished one (the manifest is written
// last and the marker removed after it).
#pragma once

#include <filesystem>
#include <string>

namespace flawforge::pipeline {

class OutputFolder {
 public:
  // Claims `out` for `command` ("merge", "export"). Throws flawforge::Error
  // for a folder that is neither empty nor this command's unfinished output.
  OutputFolder(const std::filesystem::path& out, const std::string& command);
  // Whether an unfinished run's files were cleared to start over.
  bool started_over() const { return started_over_; }
  // The output is complete: removes the marker.
  void Done();

 private:
  std::filesystem::path out_;
  bool started_over_ = false;
};

}  // namespace flawforge::pipeline
