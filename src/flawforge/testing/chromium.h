// Loads an HTML page in headless Chromium from tests: a screenshot and the
// DOM after load. scripts/setup installs chromium; a missing one is a test
// failure, never a skip, so that CI cannot pass without the check.
#pragma once

#include <gtest/gtest.h>
#include <poll.h>
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <cstdlib>
#include <filesystem>
#include <nlohmann/json.hpp>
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

// A headless Chromium driven over the DevTools protocol on a pipe
// (--remote-debugging-pipe: JSON messages separated by NUL bytes on fds 3
// and 4), for tests that click on a page: one tab, script evaluated in it.
class ChromiumSession {
 public:
  // Starts Chromium (profile and stderr in `work_dir`) with one blank tab.
  explicit ChromiumSession(const std::filesystem::path& work_dir) {
    int to_child[2], from_child[2];
    if (pipe(to_child) != 0 || pipe(from_child) != 0) return;
    std::fflush(stdout);
    std::fflush(stderr);
    pid_ = fork();
    if (pid_ == 0) {
      dup2(to_child[0], 3);
      dup2(from_child[1], 4);
      const std::string err = (work_dir / "chromium_stderr.txt").string();
      if (!freopen(err.c_str(), "w", stderr) || !freopen("/dev/null", "w", stdout)) _exit(127);
      const std::string profile = "--user-data-dir=" + (work_dir / "chromium_profile").string();
      execlp("chromium", "chromium", "--headless", "--no-sandbox", "--disable-gpu",
             "--disable-background-networking", "--remote-debugging-pipe", profile.c_str(),
             "about:blank", static_cast<char*>(nullptr));
      _exit(127);
    }
    close(to_child[0]);
    close(from_child[1]);
    out_ = to_child[1];
    in_ = from_child[0];
    const nlohmann::json target = Call("Target.createTarget", {{"url", "about:blank"}}, false);
    if (!target.contains("targetId")) return;
    const nlohmann::json attached =
        Call("Target.attachToTarget", {{"targetId", target["targetId"]}, {"flatten", true}}, false);
    session_ = attached.value("sessionId", std::string());
  }
  ~ChromiumSession() {
    if (out_ >= 0) {
      const std::string close_msg = "{\"id\":999999,\"method\":\"Browser.close\"}";
      (void)!write(out_, close_msg.c_str(), close_msg.size() + 1);
      close(out_);
    }
    if (in_ >= 0) close(in_);
    if (pid_ > 0) {
      for (int i = 0; i < 50 && waitpid(pid_, nullptr, WNOHANG) == 0; ++i) usleep(100000);
      kill(pid_, SIGKILL);
      waitpid(pid_, nullptr, 0);
    }
  }
  ChromiumSession(const ChromiumSession&) = delete;
  ChromiumSession& operator=(const ChromiumSession&) = delete;

  // Whether Chromium started and the tab is attached.
  bool ok() const { return !session_.empty(); }

  // Loads `url` in the tab.
  void Navigate(const std::string& url) { Call("Page.navigate", {{"url", url}}, true); }

  // The value of a script expression in the tab (JSON; null on failure).
  nlohmann::json Eval(const std::string& expression) {
    const nlohmann::json r =
        Call("Runtime.evaluate",
             {{"expression", expression}, {"returnByValue", true}, {"awaitPromise", true}}, true);
    if (!r.contains("result") || !r["result"].contains("value")) return nullptr;
    return r["result"]["value"];
  }

  // Evaluates `expression` every 100 ms until it is true or `seconds` pass.
  bool WaitFor(const std::string& expression, double seconds = 20.0) {
    for (double t = 0; t < seconds; t += 0.1) {
      if (Eval(expression) == true) return true;
      usleep(100000);
    }
    return false;
  }

 private:
  // Sends a command and returns its result, skipping events (empty on a
  // timeout or a closed pipe).
  nlohmann::json Call(const std::string& method, const nlohmann::json& params, bool in_tab) {
    if (out_ < 0) return nlohmann::json::object();
    nlohmann::json msg = {{"id", ++next_id_}, {"method", method}, {"params", params}};
    if (in_tab) msg["sessionId"] = session_;
    const std::string text = msg.dump();
    if (write(out_, text.c_str(), text.size() + 1) != static_cast<ssize_t>(text.size() + 1)) {
      return nlohmann::json::object();
    }
    for (int waited_ms = 0; waited_ms < kChromiumTimeoutSeconds * 1000;) {
      const size_t end = buffer_.find('\0');
      if (end != std::string::npos) {
        const nlohmann::json reply = nlohmann::json::parse(buffer_.substr(0, end), nullptr, false);
        buffer_.erase(0, end + 1);
        if (reply.is_object() && reply.value("id", -1) == next_id_) {
          return reply.value("result", nlohmann::json::object());
        }
        continue;
      }
      pollfd p{in_, POLLIN, 0};
      if (poll(&p, 1, 100) <= 0) {
        waited_ms += 100;
        continue;
      }
      char chunk[65536];
      const ssize_t n = read(in_, chunk, sizeof(chunk));
      if (n <= 0) return nlohmann::json::object();
      buffer_.append(chunk, static_cast<size_t>(n));
    }
    return nlohmann::json::object();
  }

  pid_t pid_ = -1;
  int out_ = -1, in_ = -1;
  int next_id_ = 0;
  std::string session_, buffer_;
};

}  // namespace flawforge::testing
