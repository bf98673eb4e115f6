#include "flawforge/review/review_server.h"

#include <httplib.h>

#include <algorithm>
#include <filesystem>
#include <map>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>
#include <random>
#include <regex>

#include "flawforge/dataset/manifest.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::review {
namespace fs = std::filesystem;
using nlohmann::json;

void ReviewOptions::Check() const {
  FF_CHECK_OPTION(!dataset.empty(), "dataset", "give the dataset folder to review");
  FF_CHECK_OPTION(host == "127.0.0.1", "host",
                  "the review page listens on 127.0.0.1 only (it writes to the dataset); reach "
                  "it from another machine through an SSH tunnel: ssh -L PORT:127.0.0.1:PORT");
  FF_CHECK_OPTION(port >= 0 && port <= 65535, "port",
                  "use a port in 1..65535, or 0 for a free one");
  FF_CHECK_OPTION(token.empty() || token.size() >= 16, "token",
                  "use a token of at least 16 characters, or none for a random one");
}

namespace {

std::string RandomToken() {
  std::random_device rd;  // the kernel's random source
  std::string out;
  static const char* kHex = "0123456789abcdef";
  for (int i = 0; i < 8; ++i) {
    const uint32_t v = rd();
    for (int k = 0; k < 4; ++k) out += kHex[(v >> (4 * k)) & 0xF];
  }
  return out;
}

// Equal strings, in time independent of where they differ.
bool SameSecret(const std::string& a, const std::string& b) {
  if (a.size() != b.size()) return false;
  unsigned char diff = 0;
  for (size_t i = 0; i < a.size(); ++i) diff |= static_cast<unsigned char>(a[i] ^ b[i]);
  return diff == 0;
}

// One sample as the page lists it.
struct Entry {
  int64_t index = 0;
  std::string split, image, source;
  std::vector<std::string> masks, types;
  double score = -1.0;  // the best critic score of its defects; -1 = none
  int width = 0, height = 0;
};

}  // namespace

struct ReviewServer::Impl {
  ReviewOptions o;
  fs::path root, manifest;
  std::vector<Entry> entries;
  std::map<int64_t, size_t> by_index;
  std::map<int64_t, std::string> decisions;
  std::mutex mu;  // decisions and the manifest's writes
  httplib::Server server;
  int port = 0;

  json SamplesJson() {
    const std::lock_guard<std::mutex> lock(mu);
    json list = json::array();
    for (const Entry& e : entries) {
      const auto it = decisions.find(e.index);
      list.push_back({{"index", e.index},
                      {"split", e.split},
                      {"types", e.types},
                      {"score", e.score < 0 ? json(nullptr) : json(e.score)},
                      {"width", e.width},
                      {"height", e.height},
                      {"source", e.source},
                      {"decision", it == decisions.end() ? "" : it->second}});
    }
    return {{"dataset", root.filename().string()}, {"samples", list}, {"progress", ProgressJson()}};
  }

  // Counts over the samples with defects (the ones under review); mu held.
  json ProgressJson() const {
    int64_t total = 0, accepted = 0, rejected = 0;
    for (const Entry& e : entries) {
      if (e.types.empty()) continue;
      ++total;
      const auto it = decisions.find(e.index);
      if (it == decisions.end()) continue;
      (it->second == "accept" ? accepted : rejected) += 1;
    }
    return {{"total", total},
            {"reviewed", accepted + rejected},
            {"accepted", accepted},
            {"rejected", rejected}};
  }

  // The sample's image as 8-bit BGR with its defects outlined in red, the
  // longer side at most `max_side` (0 = as is).
  std::string RenderPng(const Entry& e, bool outline, int max_side) const {
    cv::Mat img = cv::imread((root / e.image).string(), cv::IMREAD_UNCHANGED);
    if (img.empty()) throw Error("cannot read the sample image", (root / e.image).string());
    if (img.depth() == CV_16U) img.convertTo(img, CV_8U, 1.0 / 257.0);
    if (img.depth() == CV_32F) img.convertTo(img, CV_8U, 255.0);
    if (img.channels() == 1) cv::cvtColor(img, img, cv::COLOR_GRAY2BGR);
    if (img.channels() == 4) cv::cvtColor(img, img, cv::COLOR_BGRA2BGR);
    double scale = 1.0;
    if (max_side > 0 && std::max(img.cols, img.rows) > max_side) {
      scale = static_cast<double>(max_side) / std::max(img.cols, img.rows);
    }
    // Outlines at the display size, so that they stay one pixel wide.
    const int up = scale < 1.0 ? 1 : std::clamp(512 / std::max(img.cols, img.rows), 1, 4);
    if (scale < 1.0) {
      cv::resize(img, img, cv::Size(), scale, scale, cv::INTER_AREA);
    } else if (up > 1) {
      cv::resize(img, img, cv::Size(), up, up, cv::INTER_NEAREST);
    }
    if (outline) {
      for (const std::string& m : e.masks) {
        cv::Mat mask = cv::imread((root / m).string(), cv::IMREAD_GRAYSCALE);
        if (mask.empty()) continue;
        cv::resize(mask, mask, img.size(), 0, 0, cv::INTER_NEAREST);
        std::vector<std::vector<cv::Point>> contours;
        cv::findContours(mask > 127, contours, cv::RETR_EXTERNAL, cv::CHAIN_APPROX_NONE);
        cv::drawContours(img, contours, -1, cv::Scalar(40, 40, 255), 1);
      }
    }
    std::vector<uchar> png;
    cv::imencode(".png", img, png);
    return std::string(png.begin(), png.end());
  }
};

ReviewServer::ReviewServer(const ReviewOptions& options) : impl_(std::make_unique<Impl>()) {
  options.Check();
  Impl& s = *impl_;
  s.o = options;
  if (s.o.token.empty()) s.o.token = RandomToken();
  s.root = fs::path(options.dataset);
  s.manifest = dataset::ManifestPath(s.root);
  std::error_code ec;
  if (fs::exists(dataset::JournalPath(s.root), ec)) {
    throw Error("this dataset is unfinished", s.root.string(),
                "finish it with flawforge generate --resume first");
  }
  if (!fs::exists(s.manifest, ec)) {
    throw Error("not a flawforge dataset (no manifest.sqlite)", s.root.string(),
                "give generate's output folder");
  }
  for (const auto& r : dataset::ReadManifestRecords(s.manifest)) {
    Entry e;
    e.index = r.index;
    e.split = r.split;
    e.source = fs::path(r.source).filename().string();
    e.width = r.width;
    e.height = r.height;
    if (dataset::SampleMaskPath(r, 0).empty()) continue;  // written without full-size samples
    e.image = r.image_path;
    for (size_t k = 0; k < r.defects.size(); ++k) e.masks.push_back(dataset::SampleMaskPath(r, k));
    for (const auto& d : r.defects) {
      if (std::find(e.types.begin(), e.types.end(), d.type) == e.types.end())
        e.types.push_back(d.type);
      if (d.params.contains("critic_score") && d.params["critic_score"].is_number()) {
        e.score = std::max(e.score, d.params["critic_score"].get<double>());
      }
    }
    s.by_index[e.index] = s.entries.size();
    s.entries.push_back(std::move(e));
  }
  if (s.entries.empty()) {
    throw Error("the dataset holds no full-size sample images to review", s.root.string(),
                "generate it with the full-size samples written (the default)");
  }
  s.decisions = dataset::ReadReviews(s.manifest);

  httplib::Server& svr = s.server;
  // Every request: the Host header names this server, and the token is right.
  svr.set_pre_routing_handler([this](const httplib::Request& req, httplib::Response& res) {
    Impl& st = *impl_;
    const std::string host = req.get_header_value("Host");
    const std::string port = std::to_string(st.port);
    if (host != "127.0.0.1:" + port && host != "localhost:" + port) {
      res.status = 403;
      res.set_content("forbidden: this server answers only to 127.0.0.1:" + port + "\n",
                      "text/plain");
      return httplib::Server::HandlerResponse::Handled;
    }
    if (!SameSecret(req.get_param_value("token"), st.o.token)) {
      res.status = 403;
      res.set_content("forbidden: open the URL flawforge review printed (it carries the token)\n",
                      "text/plain");
      return httplib::Server::HandlerResponse::Handled;
    }
    res.set_header("Cache-Control", "no-store");
    res.set_header("X-Content-Type-Options", "nosniff");
    return httplib::Server::HandlerResponse::Unhandled;
  });
  svr.Get("/", [](const httplib::Request&, httplib::Response& res) {
    res.set_header("Content-Security-Policy",
                   "default-src 'self'; img-src 'self'; script-src 'unsafe-inline'; style-src "
                   "'unsafe-inline'");
    res.set_content(ReviewPage(), "text/html; charset=utf-8");
  });
  svr.Get("/api/samples", [this](const httplib::Request&, httplib::Response& res) {
    res.set_content(impl_->SamplesJson().dump(), "application/json");
  });
  svr.Get(R"(/image/(\d+))", [this](const httplib::Request& req, httplib::Response& res) {
    Impl& st = *impl_;
    const auto it = st.by_index.find(std::stoll(req.matches[1]));
    if (it == st.by_index.end()) {
      res.status = 404;
      return;
    }
    const bool outline = req.get_param_value("outline") != "0";
    const int size = req.has_param("size")
                         ? std::clamp(std::atoi(req.get_param_value("size").c_str()), 16, 4096)
                         : 0;
    res.set_content(st.RenderPng(st.entries[it->second], outline, size), "image/png");
  });
  // A file of the dataset by its path relative to the folder; nothing outside it.
  svr.Get("/file", [this](const httplib::Request& req, httplib::Response& res) {
    Impl& st = *impl_;
    std::error_code fec;
    const fs::path root = fs::weakly_canonical(st.root, fec);
    const fs::path want = fs::weakly_canonical(st.root / req.get_param_value("path"), fec);
    const auto [end, _] = std::mismatch(root.begin(), root.end(), want.begin(), want.end());
    if (fec || end != root.end() || !fs::is_regular_file(want, fec)) {
      res.status = 404;
      res.set_content("no such file in the dataset\n", "text/plain");
      return;
    }
    const std::string ext = want.extension().string();
    res.set_content(ReadFile(want), ext == ".png" ? "image/png" : "application/octet-stream");
  });
  svr.Post("/api/review", [this](const httplib::Request& req, httplib::Response& res) {
    Impl& st = *impl_;
    json body;
    try {
      body = json::parse(req.body);
    } catch (const json::exception&) {
      res.status = 400;
      return;
    }
    const int64_t index = body.value("index", int64_t{-1});
    const std::string decision = body.value("decision", std::string("?"));
    if (!st.by_index.count(index) ||
        (decision != "accept" && decision != "reject" && !decision.empty())) {
      res.status = 400;
      res.set_content("give {index, decision: accept | reject | \"\"}\n", "text/plain");
      return;
    }
    const std::lock_guard<std::mutex> lock(st.mu);
    try {
      dataset::WriteReview(st.manifest, index, decision);
    } catch (const Error& e) {
      res.status = 500;
      res.set_content(e.Format(), "text/plain");
      return;
    }
    if (decision.empty()) {
      st.decisions.erase(index);
    } else {
      st.decisions[index] = decision;
    }
    res.set_content(
        json{{"index", index}, {"decision", decision}, {"progress", st.ProgressJson()}}.dump(),
        "application/json");
  });

  if (options.port == 0) {
    s.port = svr.bind_to_any_port(options.host);
  } else {
    s.port = svr.bind_to_port(options.host, options.port) ? options.port : -1;
  }
  if (s.port <= 0) {
    throw Error("cannot listen on " + options.host + ":" + std::to_string(options.port), {},
                "the port may be in use: choose another (--port) or leave it out for a free one");
  }
}

ReviewServer::~ReviewServer() { impl_->server.stop(); }

int ReviewServer::port() const { return impl_->port; }
const std::string& ReviewServer::token() const { return impl_->o.token; }
std::string ReviewServer::url() const {
  return "http://127.0.0.1:" + std::to_string(impl_->port) + "/?token=" + impl_->o.token;
}
void ReviewServer::Serve() { impl_->server.listen_after_bind(); }
void ReviewServer::Stop() { impl_->server.stop(); }

}  // namespace flawforge::review
