// Route 3's commands: train-generator, review.
#include <pthread.h>
#include <unistd.h>

#include <cerrno>
#include <csignal>
#include <cstdio>
#include <memory>
#include <thread>

#include "flawforge/exe/commands.h"
#include "flawforge/learn/diffusion.h"
#include "flawforge/review/review_server.h"
#include "flawforge/util/error.h"

namespace flawforge::exe {
namespace {

// The review server's stop pipe (read end, write end) and its signal
// handler, which only writes to it (async-signal-safe).
int g_stop_pipe[2] = {-1, -1};  // NOLINT: shared with a signal handler

extern "C" void OnStopSignal(int /*signal*/) {
  const char byte = 1;
  const ssize_t n = ::write(g_stop_pipe[1], &byte, 1);
  (void)n;
}

}  // namespace

void AddTrainGeneratorCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "train-generator",
      "Train route 3's defect generator (a mask-conditioned inpainting diffusion model) on good "
      "photos and a few real defects with masks");
  auto o = std::make_shared<learn::GeneratorTrainOptions>();
  auto preset = std::make_shared<std::string>("cpu");
  auto seed = std::make_shared<int64_t>(0);
  cmd->add_option("--good", o->good, "Good photos: a folder (recursive) or quoted glob")
      ->required();
  cmd->add_option("--defects", o->defects,
                  "Real defect photos with masks: DIR/<type>/NAME.jpg + NAME.png (or "
                  "NAME_mask.png), an MVTec AD category, or a list file")
      ->required();
  cmd->add_option("-o,--output", o->output_dir, "Model folder to write")->required();
  cmd->add_option("--preset", *preset,
                  "cpu (64-px crops, 32 channels, 3000 + 5000 steps: about an hour on 2 cores) "
                  "or quality (96-px crops, 64 channels, 4 levels, 12k + 24k steps)");
  auto* crop = cmd->add_option("--crop", o->crop, "Training crop side, pixels");
  auto* base = cmd->add_option("--channels-base", o->base_channels, "UNet channels at level 1");
  auto* batch = cmd->add_option("--batch", o->batch_size, "Crops per step");
  auto* surface =
      cmd->add_option("--surface-steps", o->surface_steps, "Steps of stage 1 (good photos)");
  auto* defect = cmd->add_option("--defect-steps", o->defect_steps, "Steps of stage 2 (defects)");
  auto* critic = cmd->add_option("--critic-steps", o->critic_steps, "Steps of the critic");
  cmd->add_option("--lr", o->lr, "Peak AdamW learning rate");
  cmd->add_option("--grow", o->grow_px, "Pixels the defect masks are grown by");
  cmd->add_option("--seed", *seed, "Seed of weights, crops, masks and noise");
  cmd->add_option("--threads", o->threads,
                  "Threads (default: all cores; a model repeats for one thread count)");
  cmd->add_option("--device", o->device, "cpu, or cuda when libtorch was built with CUDA");
  cmd->add_flag("--resume", o->resume, "Continue the folder's interrupted training");
  cmd->add_option("--max-steps", o->max_steps_this_run,
                  "Stop after this many steps of this run, with a checkpoint to --resume from");
  cmd->callback([=] {
    if (*seed < 0) throw Error("--seed must be >= 0", {}, "use a non-negative integer");
    o->seed = static_cast<uint64_t>(*seed);
    const learn::GeneratorTrainOptions p = learn::ApplyGeneratorPreset(*preset, *o);
    PresetUnlessGiven(crop, o->crop, p.crop);
    PresetUnlessGiven(base, o->base_channels, p.base_channels);
    PresetUnlessGiven(batch, o->batch_size, p.batch_size);
    PresetUnlessGiven(surface, o->surface_steps, p.surface_steps);
    PresetUnlessGiven(defect, o->defect_steps, p.defect_steps);
    PresetUnlessGiven(critic, o->critic_steps, p.critic_steps);
    o->mults = p.mults;
    o->preset = p.preset;
    const learn::GeneratorTrainResult r = learn::TrainGenerator(*o);
    if (!r.finished) {
      std::printf("stopped before the end; continue with the same command and --resume\n");
      return;
    }
    std::printf(
        "trained on %lld good photo(s) and %lld defect(s) of %zu type(s) in %.0f s; "
        "critic accuracy %.3f\n",
        static_cast<long long>(r.good_images), static_cast<long long>(r.defects), r.types.size(),
        r.seconds, r.critic_accuracy);
    std::printf("model in %s; use it with generator: diffusion (diffusion.model: %s)\n",
                o->output_dir.c_str(), o->output_dir.c_str());
  });
}

void AddReviewCommand(CLI::App& app) {
  auto* cmd = app.add_subcommand(
      "review",
      "Serve the experts' review page of a dataset on 127.0.0.1 (accept / reject each sample; "
      "decisions go to its manifest at once)");
  auto o = std::make_shared<review::ReviewOptions>();
  cmd->add_option("dataset", o->dataset, "Dataset folder (generate's output)")->required();
  cmd->add_option("--port", o->port, "Port (default: a free one)");
  cmd->add_option("--host", o->host, "Address to listen on: only 127.0.0.1 is allowed");
  cmd->callback([o] {
    // SIGINT / SIGTERM stop the server through a pipe: the handler (process
    // wide, so whichever thread the kernel picks runs it; blocking the
    // signals with sigwait missed the threads libraries start before main,
    // and SIGTERM then killed the process) writes a byte, a thread reads it
    // and stops the server. Every decision it answered is already in the
    // manifest either way.
    if (::pipe(g_stop_pipe) != 0) {
      throw Error("could not create a pipe for the stop signals", "review",
                  "check the process's limit of open files (ulimit -n)");
    }
    struct sigaction on_stop {};
    on_stop.sa_handler = OnStopSignal;
    sigemptyset(&on_stop.sa_mask);
    sigaction(SIGINT, &on_stop, nullptr);
    sigaction(SIGTERM, &on_stop, nullptr);
    review::ReviewServer server(*o);
    std::printf(
        "review %s at\n  %s\n(only on this machine; Ctrl-C stops it, decisions are saved "
        "as they are made)\n",
        o->dataset.c_str(), server.url().c_str());
    std::fflush(stdout);
    std::thread waiter([&] {
      char byte = 0;
      while (::read(g_stop_pipe[0], &byte, 1) < 0 && errno == EINTR) {
      }
      server.Stop();
    });
    server.Serve();
    // Served to the end without a signal (listening failed): wake the waiter.
    OnStopSignal(0);
    waiter.join();
    signal(SIGINT, SIG_DFL);
    signal(SIGTERM, SIG_DFL);
  });
}

}  // namespace flawforge::exe
