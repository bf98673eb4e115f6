// `flawforge review OUT`: the experts' review of a generated dataset, as in
// the paper (§4): a page served on 127.0.0.1 only, behind a random token in
// its URL, with the samples on a grid (defects outlined), zoom, filters by
// type, score and decision, accept / reject by button or key, and progress.
// Each decision is written to the dataset's manifest.sqlite at once
// (dataset/manifest.h: WriteReview), so a killed server loses nothing;
// `flawforge export OUT --reviewed` then keeps the accepted samples.
//
// What the server refuses: any address but 127.0.0.1 to listen on; a request
// whose Host header is not 127.0.0.1 or localhost at its port (a page on
// another site cannot reach it by rebinding a name to 127.0.0.1); a request
// without the token; a file outside the dataset folder.
#pragma once

#include <memory>
#include <string>

namespace flawforge::review {

struct ReviewOptions {
  // A finished dataset (generate's output folder).
  std::string dataset;
  // Address to listen on: only 127.0.0.1 is accepted (the page writes to
  // the dataset; it is not for the network).
  std::string host = "127.0.0.1";
  // Port; 0 = a free one.
  int port = 0;
  // The token the URL must carry; empty = 128 random bits (hex).
  std::string token;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

class ReviewServer {
 public:
  // Reads the dataset's manifest and binds the port. Throws flawforge::Error
  // for an unfinished or missing dataset, another host, or a port in use.
  explicit ReviewServer(const ReviewOptions& options);
  ~ReviewServer();
  ReviewServer(const ReviewServer&) = delete;
  ReviewServer& operator=(const ReviewServer&) = delete;

  int port() const;
  const std::string& token() const;
  // http://127.0.0.1:PORT/?token=TOKEN
  std::string url() const;
  // Serves requests until Stop() (blocking).
  void Serve();
  // Makes Serve() return; thread-safe.
  void Stop();

  struct Impl;

 private:
  std::unique_ptr<Impl> impl_;
};

// The review page (HTML, CSS and script in one file).
const std::string& ReviewPage();

}  // namespace flawforge::review
