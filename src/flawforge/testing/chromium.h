// Loads an HTML page in headless Chromium from tests: a screenshot and the
// DOM after load. scripts/setup installs chromium; a missing one is a test
// failure, never a skip, so that CI cannot pass without the check.
#pragma once

#include <gtest/gtest.h>

#include <cstdlib>
#include <filesystem>
#include <opencv2/core.hpp>
#include <opencv2/imgcodecs.hpp>
#include <string>
#include <vector>

#include "flawforge/testing/cli_runner.h"
#include "flawforge/util/file.h"

namespace flawforge::testing {

// What Chromium made of a page.
struct ChromiumPage {
  // The window's screenshot, 8-bit grey.
  cv::Mat screenshot;
  // The DOM as serialised after load (--dump-dom).
  std::string dom;
};

// Seconds each Chromium run may take before it is killed.
inline constexpr int kChromiumTimeoutSeconds = 60;

// Runs headless Chromium with `args` (flags that keep it off the network and
// the GPU, a profile in `work_dir`); stdout to `stdout_path`, stderr to
// `work_dir`/chromium_stderr.txt. Fails on a missing chromium, a timeout or a
// non-zero exit, with Chromium's last words in the message.
inline ::testing::AssertionResult RunChromium(const std::vector<std::string>& args,
                                              const std::filesystem::path& work_dir,
                                              const std::filesystem::path& stdout_path) {
  if (std::system("command -v chromium > /dev/null 2>&1") != 0) {
    return ::testing::AssertionFailure()
           << "chromium is not installed (scripts/setup installs it; apt-get install chromium)";
  }
  std::vector<std::string> argv = {std::to_string(kChromiumTimeoutSeconds),
                                   "chromium",
                                   "--headless",
                                   "--no-sandbox",
                                   "--disable-gpu",
                                   "--disable-background-networking",
                                   "--user-data-dir=" + (work_dir / "chromium_profile").string()};
  argv.insert(argv.end(), args.begin(), args.end());
  const std::filesystem::path err = work_dir / "chromium_stderr.txt";
  const int code = WaitForExit(SpawnProgram("timeout", argv, stdout_path, err));
  if (code == 0) return ::testing::AssertionSuccess();
  const std::string log = ReadFile(err);
  auto failure = ::testing::AssertionFailure();
  if (code == 124) {
    failure << "chromium ran past " << kChromiumTimeoutSeconds << " s";
  } else {
    failure << "chromium exited with status " << code;
  }
  return failure << " (" << err.string()
                 << " ends: " << log.substr(log.size() > 2000 ? log.size() - 2000 : 0) << ")";
}

// Loads the HTML file `html` in a `width` x `height` window and fills `page`
// with its screenshot and DOM (scratch files go to `work_dir`). Fails, with
// the reason, when Chromium is missing or fails, or the screenshot is not
// `width` wide or looks blank (grey standard deviation ≤ 10).
inline ::testing::AssertionResult LoadInChromium(const std::filesystem::path& html,
                                                 const std::filesystem::path& work_dir, int width,
                                                 int height, ChromiumPage* page) {
  const std::string url = "file://" + std::filesystem::absolute(html).string();
  const std::filesystem::path png = work_dir / "chromium_shot.png";
  const std::filesystem::path dom = work_dir / "chromium_dom.html";
  const std::filesystem::path log = work_dir / "chromium_stdout.txt";
  auto shot =
      RunChromium({"--screenshot=" + png.string(),
                   "--window-size=" + std::to_string(width) + "," + std::to_string(height), url},
                  work_dir, log);
  if (!shot) return shot;
  page->screenshot = cv::imread(png.string(), cv::IMREAD_GRAYSCALE);
  if (page->screenshot.empty()) {
    return ::testing::AssertionFailure() << "chromium wrote no readable screenshot " << png;
  }
  if (page->screenshot.cols != width) {
    return ::testing::AssertionFailure()
           << "the screenshot is " << page->screenshot.cols << " px wide, not " << width;
  }
  cv::Scalar mean, stddev;
  cv::meanStdDev(page->screenshot, mean, stddev);
  if (stddev[0] <= 10.0) {
    return ::testing::AssertionFailure()
           << "the screenshot looks blank (grey standard deviation " << stddev[0] << ")";
  }
  auto dumped = RunChromium({"--dump-dom", url}, work_dir, dom);
  if (!dumped) return dumped;
  page->dom = ReadFile(dom);
  return ::testing::AssertionSuccess();
}

}  // namespace flawforge::testing
