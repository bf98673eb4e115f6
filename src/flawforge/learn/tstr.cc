// The TSTR / TRTS protocols: train on one dataset, evaluate on the other.
#include <string>

#include "flawforge/learn/train.h"
#include "flawforge/learn/train_internal.h"
#include "flawforge/util/error.h"

namespace flawforge::learn {

void TstrOptions::Check() const {
  FF_CHECK_OPTION(!synthetic.empty(), "synthetic", "name the synthetic dataset (--synthetic)");
  FF_CHECK_OPTION(!real.empty(), "real", "name the real dataset (--real)");
  FF_CHECK_OPTION(!output_dir.empty(), "output", "name the output folder (-o)");
  FF_CHECK_OPTION(protocol == "tstr" || protocol == "trts", "protocol", "use tstr or trts");
  FF_CHECK_OPTION(calibrate_rule.empty() || !calibrate.empty(), "calibrate-rule",
                  "give --calibrate DIR (good photos) for the rule to apply to");
  if (!calibrate_rule.empty()) ParseThresholdRule(calibrate_rule);
}

TstrResult RunTstr(const TstrOptions& o) {
  o.Check();
  const bool tstr = o.protocol == "tstr";
  TrainOptions t = o.train;
  t.dataset = tstr ? o.synthetic : o.real;
  t.output_dir = (fs::path(o.output_dir) / "model").string();
  TstrResult r;
  r.train = Train(t);
  if (!r.train.finished) return r;
  EvaluateOptions e;
  e.model_dir = t.output_dir;
  e.dataset = tstr ? o.real : o.synthetic;
  e.output_dir = o.output_dir;
  e.threads = t.threads;
  e.title = tstr ? "TSTR: trained on synthetic, tested on real"
                 : "TRTS: trained on real, tested on synthetic";
  e.calibrate = o.calibrate;
  e.threshold_rule = o.calibrate_rule;  // empty unless --calibrate (Check)
  e.provenance = {{"protocol", o.protocol},
                  {"trained on", t.dataset},
                  {"threshold", o.calibrate.empty() ? train_internal::RuleText(t.threshold_rule) +
                                                          " on the training set's validation"
                                                    : "set on the good photos in " + o.calibrate}};
  r.evaluate = Evaluate(e);
  return r;
}

}  // namespace flawforge::learn
