#include "flawforge/review/review_server.h"

#include <arpa/inet.h>
#include <gtest/gtest.h>
#include <httplib.h>
#include <ifaddrs.h>
#include <netinet/in.h>
#include <signal.h>

#include <cctype>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <thread>

#include "flawforge/dataset/manifest.h"
#include "flawforge/pipeline/export.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/testing/chromium.h"
#include "flawforge/testing/cli_runner.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::review {
namespace {

using flawforge::testing::ErrorOf;
using flawforge::testing::ScratchDir;
using nlohmann::json;
namespace fs = std::filesystem;

// A small route-1 dataset on the built-in surface: half of it defect-free.
void MakeDataset(const fs::path& dir) {
  WriteFileAtomic(dir / "recipe.yaml",
                  "version: 1\nseed: 2\ncount: 6\n"
                  "input: {builtin: {width: 64, height: 48}}\n"
                  "generator: surface\n"
                  "surface:\n  defect_free_fraction: 0.5\n"
                  "  defects: [{type: pit, radius_mm: 0.3}]\n"
                  "writers: {imagefolder: {}}\n");
  pipeline::GenerateOptions g;
  g.recipe_path = (dir / "recipe.yaml").string();
  g.output_dir = (dir / "data").string();
  g.threads = 1;
  g.progress = false;
  pipeline::RunGenerate(g);
}

// A server on a thread for the test's lifetime.
struct Running {
  explicit Running(const ReviewOptions& o) : server(o), thread([this] { server.Serve(); }) {
    for (int i = 0; i < 100; ++i) {  // until it answers
      httplib::Client c("127.0.0.1", server.port());
      if (c.Get("/")) break;
      std::this_thread::sleep_for(std::chrono::milliseconds(20));
    }
  }
  ~Running() {
    server.Stop();
    thread.join();
  }
  ReviewServer server;
  std::thread thread;
};

std::string Q(const ReviewServer& s, const std::string& path, const std::string& extra = "") {
  return path + "?token=" + s.token() + extra;
}

TEST(ReviewServerTest, RefusesRequestsWithoutTheTokenOtherHostsAndPathsOutside) {
  ScratchDir dir;
  MakeDataset(dir.path());
  ReviewOptions o;
  o.dataset = (dir / "data").string();
  Running r(o);
  httplib::Client c("127.0.0.1", r.server.port());
  auto res = c.Get("/api/samples");
  ASSERT_TRUE(res);
  EXPECT_EQ(res->status, 403);
  EXPECT_EQ(c.Get("/api/samples?token=0123456789abcdef0123456789abcdef")->status, 403);
  EXPECT_EQ(c.Get(Q(r.server, "/api/samples"))->status, 200);
  EXPECT_EQ(c.Get(Q(r.server, "/"))->status, 200);
  // A page elsewhere that rebinds a name to 127.0.0.1 sends its own Host.
  EXPECT_EQ(c.Get(Q(r.server, "/api/samples"),
                  {{"Host", "evil.example:" + std::to_string(r.server.port())}})
                ->status,
            403);
  // Files of the dataset only.
  EXPECT_EQ(c.Get(Q(r.server, "/file", "&path=manifest.jsonl"))->status, 200);
  EXPECT_EQ(c.Get(Q(r.server, "/file", "&path=../recipe.yaml"))->status, 404);
  EXPECT_EQ(c.Get(Q(r.server, "/file", "&path=/etc/passwd"))->status, 404);
  EXPECT_EQ(c.Get(Q(r.server, "/file", "&path=%2e%2e/%2e%2e/etc/passwd"))->status, 404);
  // Listening anywhere but 127.0.0.1 is refused; no other address of this
  // machine reaches the server.
  ReviewOptions any = o;
  any.host = "0.0.0.0";
  EXPECT_NE(ErrorOf([&] { ReviewServer s(any); }).find("127.0.0.1 only"), std::string::npos);
  ifaddrs* addrs = nullptr;
  ASSERT_EQ(getifaddrs(&addrs), 0);
  int others = 0;
  for (ifaddrs* a = addrs; a != nullptr; a = a->ifa_next) {
    if (a->ifa_addr == nullptr || a->ifa_addr->sa_family != AF_INET) continue;
    char ip[INET_ADDRSTRLEN];
    inet_ntop(AF_INET, &reinterpret_cast<sockaddr_in*>(a->ifa_addr)->sin_addr, ip, sizeof(ip));
    if (std::string(ip).rfind("127.", 0) == 0) continue;
    ++others;
    httplib::Client other(ip, r.server.port());
    other.set_connection_timeout(1);
    EXPECT_FALSE(other.Get(Q(r.server, "/api/samples"))) << ip;
  }
  freeifaddrs(addrs);
  RecordProperty("other_addresses_tried", others);
}

TEST(ReviewServerTest, DecisionsReachTheManifestAtOnceAndExportKeepsTheAccepted) {
  ScratchDir dir;
  MakeDataset(dir.path());
  const fs::path data = dir / "data";
  ReviewOptions o;
  o.dataset = data.string();
  std::vector<int64_t> defective;
  {
    Running r(o);
    httplib::Client c("127.0.0.1", r.server.port());
    const json list = json::parse(c.Get(Q(r.server, "/api/samples"))->body);
    for (const auto& s : list["samples"]) {
      if (!s["types"].empty()) defective.push_back(s["index"].get<int64_t>());
    }
    ASSERT_GE(defective.size(), 2u);
    EXPECT_EQ(list["progress"]["total"], defective.size());
    auto post = [&](int64_t index, const std::string& d) {
      return c.Post(Q(r.server, "/api/review"), json{{"index", index}, {"decision", d}}.dump(),
                    "application/json");
    };
    const auto accepted = post(defective[0], "accept");
    ASSERT_EQ(accepted->status, 200);
    EXPECT_EQ(json::parse(accepted->body)["progress"]["reviewed"], 1);
    // In the manifest before the server stops (a kill now loses nothing).
    EXPECT_EQ(dataset::ReadReviews(dataset::ManifestPath(data)).at(defective[0]), "accept");
    EXPECT_EQ(post(defective[1], "reject")->status, 200);
    EXPECT_EQ(post(defective[1], "maybe")->status, 400);
    EXPECT_EQ(post(12345, "accept")->status, 400);
    const auto image = c.Get(Q(r.server, "/image/" + std::to_string(defective[0]), "&size=64"));
    ASSERT_EQ(image->status, 200);
    EXPECT_EQ(image->get_header_value("Content-Type"), "image/png");
  }
  // A new server reads the decisions back.
  {
    Running r(o);
    httplib::Client c("127.0.0.1", r.server.port());
    const json list = json::parse(c.Get(Q(r.server, "/api/samples"))->body);
    for (const auto& s : list["samples"]) {
      if (s["index"] == defective[0]) {
        EXPECT_EQ(s["decision"], "accept");
      }
      if (s["index"] == defective[1]) {
        EXPECT_EQ(s["decision"], "reject");
      }
    }
  }
  pipeline::ExportOptions e;
  e.dataset = data.string();
  e.output_dir = (dir / "exported").string();
  const pipeline::ExportResult r = pipeline::RunExport(e);
  EXPECT_EQ(r.rejected, 1);
  EXPECT_EQ(r.unreviewed, static_cast<int64_t>(defective.size()) - 2);
  const auto records = dataset::ReadManifestRecords(dataset::ManifestPath(dir / "exported"));
  EXPECT_EQ(static_cast<int64_t>(records.size()), r.kept);
  int with_defects = 0;
  for (const auto& rec : records) {
    if (!rec.defects.empty()) {
      ++with_defects;
      EXPECT_EQ(rec.index, defective[0]);
    }
    for (const auto& f : rec.files) EXPECT_TRUE(fs::exists(dir / "exported" / f.path)) << f.path;
  }
  EXPECT_EQ(with_defects, 1);
  EXPECT_NE(ErrorOf([&] { pipeline::RunExport(e); }).find("not empty"), std::string::npos);
}

TEST(ReviewServerTest, AcceptInChromiumSurvivesAReload) {
  ScratchDir dir;
  MakeDataset(dir.path());
  ReviewOptions o;
  o.dataset = (dir / "data").string();
  Running r(o);
  flawforge::testing::ChromiumSession chrome(dir.path());
  ASSERT_TRUE(chrome.ok()) << "chromium did not start (scripts/setup installs it); see "
                           << (dir / "chromium_stderr.txt");
  chrome.Navigate(r.server.url());
  ASSERT_TRUE(chrome.WaitFor("document.body && document.body.dataset.ready === '1'"));
  const json first = chrome.Eval("Number(document.querySelector('.tile').dataset.index)");
  ASSERT_TRUE(first.is_number());
  EXPECT_EQ(chrome.Eval("document.querySelectorAll('.tile').length > 0"), true);
  chrome.Eval("document.querySelector('.tile button.accept').click(); 1");
  ASSERT_TRUE(chrome.WaitFor("document.getElementById('progress').textContent.startsWith('1 of')"));
  // Reloaded: the decision is still there (shown with every sample listed).
  chrome.Navigate(r.server.url());
  ASSERT_TRUE(chrome.WaitFor("document.body && document.body.dataset.ready === '1'"));
  EXPECT_EQ(chrome.Eval("document.getElementById('progress').textContent.startsWith('1 of')"),
            true);
  chrome.Eval("const f = document.getElementById('fstatus'); f.value = ''; f.onchange(); 1");
  const std::string tile = "document.querySelector('.tile[data-index=\"" +
                           std::to_string(first.get<int64_t>()) + "\"]')";
  EXPECT_EQ(chrome.Eval(tile + ".classList.contains('accept')"), true);
  EXPECT_EQ(dataset::ReadReviews(dataset::ManifestPath(dir / "data")).at(first.get<int64_t>()),
            "accept");
}

// `flawforge review` killed with SIGKILL while decisions stream in: every
// decision it answered is in the manifest (at most the one in flight is
// lost or kept), the manifest still reads, and a new server started on the
// same dataset (the documented way on) continues to the decisions of an
// uninterrupted session.
TEST(ReviewServerTest, KilledServerKeepsEveryAnsweredDecision) {
  ScratchDir dir;
  MakeDataset(dir.path());
  const fs::path data = dir / "data";
  std::vector<int64_t> indices;
  for (const auto& r : dataset::ReadManifestRecords(dataset::ManifestPath(data))) {
    if (!r.defects.empty()) indices.push_back(r.index);
  }
  ASSERT_GE(indices.size(), 2u);
  // The session: 300 decisions, cycling over the samples and flipping.
  std::vector<std::pair<int64_t, std::string>> session;
  for (int k = 0; k < 300; ++k) {
    session.emplace_back(indices[static_cast<size_t>(k) % indices.size()],
                         (k / indices.size()) % 2 == 0 ? "accept" : "reject");
  }
  std::map<int64_t, std::string> expected;
  for (const auto& [i, d] : session) expected[i] = d;

  struct Server {
    pid_t pid = 0;
    int port = 0;
    std::string token;
  };
  auto start = [&](const std::string& name) {
    fs::create_directories(dir / name);
    Server s;
    s.pid = testing::SpawnCli({"review", data.string()}, dir / name);
    // The URL it prints: http://127.0.0.1:PORT/?token=TOKEN (parsed by hand:
    // GCC 12 warns falsely inside std::regex under ASan, an error with -Werror).
    const std::string prefix = "http://127.0.0.1:";
    for (int i = 0; i < 500 && s.port == 0; ++i) {
      std::this_thread::sleep_for(std::chrono::milliseconds(10));
      std::error_code ec;
      if (!fs::exists(dir / name / "stdout.txt", ec)) continue;  // not yet opened by the child
      const std::string out = ReadFile(dir / name / "stdout.txt");
      const size_t at = out.find(prefix);
      const size_t token_at = out.find("/?token=", at);
      if (at == std::string::npos || token_at == std::string::npos) continue;
      size_t token_end = token_at + 8;
      while (token_end < out.size() && std::isalnum(static_cast<unsigned char>(out[token_end]))) {
        ++token_end;
      }
      s.port = std::stoi(out.substr(at + prefix.size(), token_at - at - prefix.size()));
      s.token = out.substr(token_at + 8, token_end - token_at - 8);
    }
    EXPECT_NE(s.port, 0) << "no URL printed";
    return s;
  };
  auto post = [](const Server& s, int64_t index, const std::string& d) {
    httplib::Client c("127.0.0.1", s.port);
    c.set_read_timeout(5, 0);
    const auto r = c.Post("/api/review?token=" + s.token,
                          json{{"index", index}, {"decision", d}}.dump(), "application/json");
    return r && r->status == 200;
  };

  Server first = start("first");
  ASSERT_NE(first.port, 0);
  std::atomic<size_t> answered{0};
  std::thread client([&] {
    for (size_t k = 0; k < session.size(); ++k) {
      if (!post(first, session[k].first, session[k].second)) return;
      answered = k + 1;
    }
  });
  while (answered < 40) std::this_thread::sleep_for(std::chrono::milliseconds(1));
  kill(first.pid, SIGKILL);
  EXPECT_EQ(testing::WaitForExit(first.pid), 128 + SIGKILL);
  client.join();
  const size_t done = answered;
  ASSERT_LT(done, session.size()) << "the session ended before the kill";

  // What the manifest holds: each sample's last answered decision, or the
  // one in flight when the server died.
  EXPECT_NO_THROW(dataset::ReadManifestRecords(dataset::ManifestPath(data)));
  const std::map<int64_t, std::string> kept = dataset::ReadReviews(dataset::ManifestPath(data));
  std::map<int64_t, std::string> answered_last;
  for (size_t k = 0; k < done; ++k) answered_last[session[k].first] = session[k].second;
  for (const auto& [i, d] : answered_last) {
    const auto& in_flight = session[done];
    const bool ok = kept.count(i) != 0 &&
                    (kept.at(i) == d || (in_flight.first == i && kept.at(i) == in_flight.second));
    EXPECT_TRUE(ok) << "sample " << i << ": answered " << d << ", manifest "
                    << (kept.count(i) ? kept.at(i) : "nothing");
  }

  // A new server takes the rest of the session.
  Server second = start("second");
  ASSERT_NE(second.port, 0);
  for (size_t k = done; k < session.size(); ++k) {
    ASSERT_TRUE(post(second, session[k].first, session[k].second)) << k;
  }
  kill(second.pid, SIGTERM);
  EXPECT_EQ(testing::WaitForExit(second.pid), 0);
  EXPECT_EQ(dataset::ReadReviews(dataset::ManifestPath(data)), expected);
}

}  // namespace
}  // namespace flawforge::review
