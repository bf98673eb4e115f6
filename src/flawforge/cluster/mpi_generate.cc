#include "flawforge/cluster/mpi_generate.h"

#include <chrono>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <nlohmann/json.hpp>
#include <opencv2/core/utility.hpp>
#include <optional>
#include <string>
#include <utility>
#include <vector>

#include "flawforge/dataset/record.h"
#include "flawforge/util/error.h"
#include "flawforge/util/log.h"
#include "flawforge/util/progress.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::cluster {
namespace {

using dataset::SampleRecord;
using nlohmann::json;
using pipeline::GenerateOptions;
using pipeline::GenerateResult;

// The messages, each a JSON text. Rank 0 sends every rank one start; then
// each rank sends reports, and rank 0 answers each with one reply, so no
// two messages between a pair of ranks ever cross.
constexpr int kTagStart = 1;   // rank 0 -> k: the recipe, or why the run cannot start
constexpr int kTagReport = 2;  // k -> rank 0: records made, a failure, a request for samples
constexpr int kTagReply = 3;   // rank 0 -> k: samples to make, stop, or (to a last report) the end

// How long a rank's main thread waits for its samples between looks at MPI.
constexpr std::chrono::milliseconds kPollWait{1};

// A failure as it travels between ranks.
struct Failure {
  bool internal = false;
  std::string what, where, fix;

  static Failure Of(const Error& e) { return {false, e.what_text(), e.where(), e.fix()}; }
  static Failure Internal(const std::string& what) { return {true, what, {}, {}}; }
  json ToJson() const {
    return {{"internal", internal}, {"what", what}, {"where", where}, {"fix", fix}};
  }
  static Failure FromJson(const json& j) {
    return {j.at("internal").get<bool>(), j.at("what").get<std::string>(),
            j.at("where").get<std::string>(), j.at("fix").get<std::string>()};
  }
  [[noreturn]] void Throw() const {
    if (internal) throw InternalError(what);
    throw Error(what, where, fix);
  }
};

json ResultToJson(const GenerateResult& r) {
  return {{"generated", r.generated},
          {"reused", r.reused},
          {"total", r.total},
          {"already_complete", r.already_complete}};
}

GenerateResult ResultFromJson(const json& j) {
  GenerateResult r;
  r.generated = j.at("generated").get<int64_t>();
  r.reused = j.at("reused").get<int64_t>();
  r.total = j.at("total").get<int64_t>();
  r.already_complete = j.at("already_complete").get<bool>();
  return r;
}

// What a rank's part of the run ends with.
struct Outcome {
  GenerateResult result;
  std::optional<Failure> failure;
};

// Outcome of a final message (rank 0's start or end).
Outcome OutcomeFromJson(const json& j) {
  Outcome o;
  if (j.contains("failure")) {
    o.failure = Failure::FromJson(j.at("failure"));
  } else {
    o.result = ResultFromJson(j.at("result"));
  }
  return o;
}

json OutcomeToJson(const Outcome& o) {
  if (o.failure) return {{"failure", o.failure->ToJson()}};
  return {{"result", ResultToJson(o.result)}};
}

// Makes the samples it is given on its own threads and collects their
// records for the rank's main thread, which alone talks MPI. After the
// first failure it starts no further sample.
class SampleMaker {
 public:
  SampleMaker(const pipeline::Plan& plan, fs::path root, int threads)
      : plan_(plan), root_(std::move(root)), pool_(threads) {}
  ~SampleMaker() {
    {
      std::lock_guard<std::mutex> lock(mu_);
      stopping_ = true;
    }
    pool_.Wait();
  }
  SampleMaker(const SampleMaker&) = delete;
  SampleMaker& operator=(const SampleMaker&) = delete;

  int threads() const { return pool_.num_threads(); }

  // Queues samples to make.
  void Add(const std::vector<int64_t>& indices) {
    for (const int64_t index : indices) {
      {
        std::lock_guard<std::mutex> lock(mu_);
        ++pending_;
      }
      pool_.Submit([this, index] { Make(index); });
    }
  }

  // Samples queued or being made.
  int64_t Pending() {
    std::lock_guard<std::mutex> lock(mu_);
    return pending_;
  }

  // Whether it wants more samples: fewer than one per thread left, and no failure.
  bool Hungry() {
    std::lock_guard<std::mutex> lock(mu_);
    return !failure_ && pending_ < pool_.num_threads();
  }

  // The records finished since the last call.
  std::vector<SampleRecord> TakeFinished() {
    std::lock_guard<std::mutex> lock(mu_);
    return std::exchange(finished_, {});
  }

  std::optional<Failure> failure() {
    std::lock_guard<std::mutex> lock(mu_);
    return failure_;
  }

  // Waits until a sample ends or `timeout` passes (or, rarely, less).
  void WaitForChange(std::chrono::milliseconds timeout) {
    std::unique_lock<std::mutex> lock(mu_);
    changed_.wait_for(lock, timeout);
  }

 private:
  void Make(int64_t index) {
    std::optional<SampleRecord> record;
    std::optional<Failure> failure;
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (failure_ || stopping_) {
        --pending_;
        return;
      }
    }
    try {
      record = pipeline::MakeSample(root_, plan_, index);
    } catch (const Error& e) {
      failure = Failure::Of(e);
    } catch (const std::exception& e) {
      failure = Failure::Internal(e.what());
    }
    {
      std::lock_guard<std::mutex> lock(mu_);
      if (record) finished_.push_back(std::move(*record));
      if (failure && !failure_) failure_ = std::move(failure);
      --pending_;
    }
    changed_.notify_all();
  }

  const pipeline::Plan& plan_;
  const fs::path root_;
  std::mutex mu_;
  std::condition_variable changed_;
  std::vector<SampleRecord> finished_;
  std::optional<Failure> failure_;
  int64_t pending_ = 0;
  bool stopping_ = false;
  ThreadPool pool_;  // last: its threads end before the members they use
};

json RecordsToJson(const std::vector<SampleRecord>& records) {
  json out = json::array();
  for (const auto& r : records) out.push_back(dataset::ToJson(r));
  return out;
}

// Rank 0: starts the run (the folder checks and the journal are its alone),
// hands out blocks of samples to itself and the others as each asks,
// commits every record, and finalises the dataset once all ranks are done.
Outcome ServeAndMake(const GenerateOptions& options, const Mpi& mpi) {
  std::optional<pipeline::GenerateRun> run;
  json start;
  try {
    run.emplace(pipeline::StartGenerate(options));
    const recipe::Recipe& rc = run->plan.recipe;
    start = {{"recipe", {{"text", rc.text}, {"path", rc.path}, {"base_dir", rc.base_dir}}},
             {"result", ResultToJson(run->result)}};
  } catch (const Error& e) {
    start = {{"failure", Failure::Of(e).ToJson()}};
  }
  for (int r = 1; r < mpi.size(); ++r) mpi.Send(r, kTagStart, start.dump());
  if (!run || run->result.already_complete) return OutcomeFromJson(start);

  cv::setNumThreads(1);
  std::unique_ptr<Progress> progress;
  if (options.progress) progress = std::make_unique<Progress>("samples", run->result.total);
  if (progress && run->result.reused) progress->Add(run->result.reused);

  std::optional<Failure> failure;
  int64_t committed = 0;
  size_t next = 0;  // into run->todo
  auto take_block = [&](int64_t want) {
    std::vector<int64_t> block;
    while (!failure && want-- > 0 && next < run->todo.size()) block.push_back(run->todo[next++]);
    return block;
  };
  std::vector<int64_t> made_by(static_cast<size_t>(mpi.size()), 0);  // committed, per rank
  auto commit = [&](const std::vector<SampleRecord>& records, int rank) {
    for (const auto& r : records) {
      try {
        run->journal->Commit(r);
        ++committed;
        ++made_by[static_cast<size_t>(rank)];
        if (progress) progress->Add(1);
      } catch (const Error& e) {
        if (!failure) failure = Failure::Of(e);
      }
    }
  };

  std::vector<int> last_reports;  // ranks that sent their last report
  SampleMaker maker(run->plan, run->root, options.threads);
  for (;;) {
    commit(maker.TakeFinished(), 0);
    if (!failure) failure = maker.failure();
    if (maker.Hungry()) maker.Add(take_block(maker.threads()));

    std::string bytes;
    int from = 0;
    bool heard = false;
    while (mpi.TryReceive(-1, kTagReport, &bytes, &from)) {
      heard = true;
      const json report = json::parse(bytes);
      std::vector<SampleRecord> records;
      for (const auto& j : report.at("records"))
        records.push_back(dataset::SampleRecordFromJson(j));
      commit(records, from);
      if (report.contains("failure") && !failure) failure = Failure::FromJson(report.at("failure"));
      if (report.at("last").get<bool>()) {
        last_reports.push_back(from);  // answered at the end, with the outcome
        continue;
      }
      const std::vector<int64_t> block = take_block(report.at("want").get<int64_t>());
      const bool stop = failure || next == run->todo.size();
      mpi.Send(from, kTagReply, json{{"samples", block}, {"stop", stop}}.dump());
    }
    const bool all_handed_out = failure || next == run->todo.size();
    if (all_handed_out && maker.Pending() == 0 &&
        static_cast<int>(last_reports.size()) == mpi.size() - 1) {
      break;
    }
    if (!heard) maker.WaitForChange(kPollWait);
  }
  commit(maker.TakeFinished(), 0);
  if (progress) progress->Finish();
  std::string per_rank;
  for (size_t r = 0; r < made_by.size(); ++r)
    per_rank += (r ? ", " : "") + std::to_string(made_by[r]);
  FF_LOG(Debug) << "samples made by ranks 0.." << mpi.size() - 1 << ": " << per_rank;

  Outcome outcome;
  outcome.result = run->result;
  outcome.result.generated = committed;
  if (!failure) {
    try {
      pipeline::FinishGenerate(*run);
    } catch (const Error& e) {
      failure = Failure::Of(e);
    }
  }
  if (failure) {
    const int64_t kept = run->result.reused + committed;
    if (failure->internal) {
      failure->what += " (the " + std::to_string(kept) + " sample(s) already written in " +
                       run->root.string() + " are kept, and --resume continues from them)";
    } else {
      failure = Failure::Of(pipeline::KeptSamplesError(
          Error(failure->what, failure->where, failure->fix), kept, run->root));
    }
    outcome.failure = failure;
  }
  const std::string end = OutcomeToJson(outcome).dump();
  for (const int r : last_reports) mpi.Send(r, kTagReply, end);
  return outcome;
}

// Any other rank: builds the plan from rank 0's recipe text, then makes
// the blocks of samples rank 0 hands it, reporting each record as it is
// made and asking for more while its threads run short.
Outcome Make(const GenerateOptions& options, const Mpi& mpi) {
  const json start = json::parse(mpi.Receive(0, kTagStart));
  if (!start.contains("recipe") || start.at("result").at("already_complete").get<bool>())
    return OutcomeFromJson(start);

  std::optional<Failure> failure;
  std::optional<pipeline::Plan> plan;
  try {
    const json& rc = start.at("recipe");
    plan.emplace(pipeline::BuildGeneratePlan(
        options,
        recipe::ParseRecipe(rc.at("text").get<std::string>(), rc.at("path").get<std::string>(),
                            rc.at("base_dir").get<std::string>())));
  } catch (const Error& e) {
    failure = Failure::Of(e);
  }
  if (!plan) {
    json last = {{"records", json::array()}, {"failure", failure->ToJson()}, {"last", true}};
    mpi.Send(0, kTagReport, last.dump());
    return OutcomeFromJson(json::parse(mpi.Receive(0, kTagReply)));
  }

  cv::setNumThreads(1);
  SampleMaker maker(*plan, fs::path(options.output_dir), options.threads);
  bool awaiting_reply = false;
  bool stopped = false;  // rank 0 has no more samples for this rank
  bool failure_sent = false;
  for (;;) {
    std::string bytes;
    if (awaiting_reply && mpi.TryReceive(0, kTagReply, &bytes)) {
      awaiting_reply = false;
      const json reply = json::parse(bytes);
      maker.Add(reply.at("samples").get<std::vector<int64_t>>());
      if (reply.at("stop").get<bool>()) stopped = true;
    }
    if (!awaiting_reply) {
      // Read before taking the records, so that none made in between is left behind.
      const bool idle = maker.Pending() == 0;
      const std::vector<SampleRecord> records = maker.TakeFinished();
      const std::optional<Failure> made_failure = maker.failure();
      if (made_failure) stopped = true;
      const bool last = stopped && idle;
      const bool want = !stopped && maker.Hungry();
      json report = {{"records", RecordsToJson(records)},
                     {"want", want ? maker.threads() : 0},
                     {"last", last}};
      if (made_failure && !failure_sent) {
        report["failure"] = made_failure->ToJson();
        failure_sent = true;
      }
      if (last || want || !records.empty() || report.contains("failure")) {
        mpi.Send(0, kTagReport, report.dump());
        if (last) break;
        awaiting_reply = true;
      }
    }
    maker.WaitForChange(kPollWait);
  }
  return OutcomeFromJson(json::parse(mpi.Receive(0, kTagReply)));
}

}  // namespace

GenerateResult RunGenerateMpi(const GenerateOptions& options, const Mpi& mpi) {
  if (mpi.size() == 1) return pipeline::RunGenerate(options);
  options.Check();
  Outcome outcome;
  try {
    outcome = mpi.rank() == 0 ? ServeAndMake(options, mpi) : Make(options, mpi);
  } catch (const std::exception& e) {
    // Every failure the others should share travels as a Failure; anything
    // else here is a bug, and waiting for this rank would hang the job.
    mpi.Abort(e.what());
  }
  if (outcome.failure) outcome.failure->Throw();
  return outcome.result;
}

}  // namespace flawforge::cluster
