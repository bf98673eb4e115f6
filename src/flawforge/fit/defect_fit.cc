#include "flawforge/fit/defect_fit.h"

#include <yaml-cpp/yaml.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <nlopt.hpp>
#include <numbers>
#include <opencv2/imgproc.hpp>
#include <sstream>

#include "flawforge/dataset/generator.h"
#include "flawforge/dataset/real_defects.h"
#include "flawforge/fit/defect_fit_report.h"
#include "flawforge/metrics/visibility.h"
#include "flawforge/photo/route.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/routes/surface/defects.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"
#include "flawforge/util/log.h"
#include "flawforge/util/registry.h"
#include "flawforge/util/strings.h"
#include "flawforge/util/thread_pool.h"

namespace flawforge::fit {
namespace {

namespace fs = std::filesystem;

std::string Lower(std::string s) {
  std::transform(s.begin(), s.end(), s.begin(),
                 [](unsigned char c) { return static_cast<char>(std::tolower(c)); });
  return s;
}

bool EndsWith(const std::string& s, const std::string& suffix) {
  return s.size() >= suffix.size() &&
         s.compare(s.size() - suffix.size(), suffix.size(), suffix) == 0;
}

std::string Flow(const YAML::Node& node) {
  if (!node.IsDefined() || node.IsNull()) return "(default)";
  YAML::Emitter out;
  out << YAML::Flow << node;
  return out.c_str();
}

std::string Num(double v) {
  char buf[32];
  std::snprintf(buf, sizeof buf, "%.4g", v);
  return buf;
}

// A number as a YAML scalar of 4 significant digits (yaml-cpp would write a
// double with 17).
YAML::Node NumNode(double v) { return YAML::Node(Num(v)); }

// ---------------------------------------------------------------------------
// The statistics the objective compares, and how.

struct ObjectiveStat {
  const char* name;
  // Compared on a log scale (positive quantities spanning decades).
  bool log;
  // Smallest spread the real values are normalised by (10 real defects can
  // agree closely by chance; this keeps one statistic from dominating).
  double floor;
  double weight;
  // Needs a ring (photometric).
  bool photometric;
  // Size or shape: measured on regions clear of the image border when there
  // are enough of them (a clipped defect's size is not its size).
  bool shape;
  // Beyond this many real spreads the distance counts twice (0 = never): a
  // shape of another class (a thin ring for a blotch: as round, as large,
  // but hollow) must cost more than what its size gains elsewhere.
  double gross = 0.0;
};

const std::vector<ObjectiveStat>& ObjectiveStats() {
  static const std::vector<ObjectiveStat> stats = {
      {"area_mm2", true, 0.15, 1.0, false, true},
      {"elongation", true, 0.1, 1.0, false, true, 2.0},
      {"solidity", false, 0.05, 1.0, false, true, 2.0},
      {"contrast", false, 0.03, 1.0, true, false},
      {"darkness_q10", false, 0.03, 0.5, true, false},
      {"darkness_q90", false, 0.03, 0.5, true, false},
      {"edge_sharpness", true, 0.1, 0.5, true, false},
      {"texture", true, 0.1, 0.5, true, false},
  };
  return stats;
}

int StatIndex(const std::string& name) {
  const auto& names = metrics::DefectStatNames();
  const auto it = std::find(names.begin(), names.end(), name);
  FF_CHECK(it != names.end());
  return static_cast<int>(it - names.begin());
}

// Fewest real regions clear of the border for shape statistics to use only those.
constexpr int kMinInteriorRegions = 3;

std::vector<double> Column(const std::vector<std::vector<double>>& rows, const ObjectiveStat& st,
                           const std::vector<bool>& has_ring, const std::vector<bool>& clipped,
                           bool interior_only) {
  const int j = StatIndex(st.name);
  std::vector<double> out;
  for (size_t i = 0; i < rows.size(); ++i) {
    if (st.photometric && !has_ring[i]) continue;
    if (st.shape && interior_only && clipped[i]) continue;
    double v = rows[i][static_cast<size_t>(j)];
    if (!std::isfinite(v)) continue;
    if (st.log) v = std::log(std::max(v, 1e-6));
    out.push_back(v);
  }
  return out;
}

double Spread(const std::vector<double>& v) {
  if (v.size() < 2) return 0.0;
  double m = 0.0;
  for (double x : v) m += x;
  m /= static_cast<double>(v.size());
  double s = 0.0;
  for (double x : v) s += (x - m) * (x - m);
  return std::sqrt(s / static_cast<double>(v.size() - 1));
}

// Regions of one side (real or synthetic) of one type.
struct StatSet {
  std::vector<std::vector<double>> rows;
  std::vector<bool> has_ring, clipped;
  void Add(const metrics::DefectStats& s) {
    rows.push_back(metrics::DefectStatValues(s));
    has_ring.push_back(s.has_ring);
    clipped.push_back(s.touches_border);
  }
  int Interior() const {
    return static_cast<int>(std::count(clipped.begin(), clipped.end(), false));
  }
  // Whether shape statistics use only regions clear of the border: when most
  // real regions are (surface defects); edge defects (chips, frays) touch it
  // by nature and are compared whole.
  bool InteriorShapes() const {
    const int n = Interior();
    return n >= kMinInteriorRegions && 2 * n >= static_cast<int>(rows.size());
  }
  std::vector<double> Values(const ObjectiveStat& st, bool interior_only) const {
    return Column(rows, st, has_ring, clipped, interior_only);
  }
};

// ---------------------------------------------------------------------------
// Fitted recipe values ("knobs"): each maps 1 or 2 variables in [0, 1] to a
// YAML value.

enum class KnobKind {
  // A positive distribution key: {uniform: [c / r, c · r]}; variables log c, log r.
  kScaleDist,
  // A fraction distribution key in [0, 1]: {uniform: [c − w, c + w]}; variables c, w.
  kFractionDist,
  // A plain number in [lo, hi].
  kScalar,
};

struct Knob {
  KnobKind kind = KnobKind::kScalar;
  // Index into surface.defects, or -1 for a key of the surface section.
  int entry = -1;
  // Path inside the entry or section: {"depth_um"}, {"tint", "strength"}, {"lights", "0", ...}.
  std::vector<std::string> path;
  // Bounds of the first variable (log c, c or the value) and of the second (log r or w).
  double lo0 = 0, hi0 = 1, lo1 = 0, hi1 = 1;
  // Starting values of the variables.
  double start0 = 0, start1 = 0;
  // Whether the key belongs to length (`_mm`) keys that the size moment
  // matching scales.
  bool length = false;
  // Largest value the distribution may reach (kScaleDist): a length key's is
  // the part's size, so that no search makes a defect longer than the part
  // (a fray longer than the photo's outline runs round it as a ring).
  double cap = std::numeric_limits<double>::infinity();
  std::string why;
  // Whether the spread (r or w) is fitted; else it stays at start1.
  bool fit_spread = true;
  int NumVars() const { return kind == KnobKind::kScalar || !fit_spread ? 1 : 2; }
  std::string Label() const {
    std::string s = entry >= 0 ? "surface.defects[" + std::to_string(entry) + "]" : "surface";
    for (const std::string& p : path) {
      s += std::isdigit(static_cast<unsigned char>(p[0])) ? "[" + p + "]" : "." + p;
    }
    return s;
  }
};

YAML::Node Walk(YAML::Node node, const std::vector<std::string>& path, size_t upto) {
  for (size_t i = 0; i < upto; ++i) {
    const std::string& p = path[i];
    if (node.IsSequence()) {
      node.reset(node[static_cast<size_t>(std::stoul(p))]);
    } else {
      node.reset(node[p]);
    }
  }
  return node;
}

YAML::Node KnobParent(YAML::Node surface, const Knob& k) {
  YAML::Node base = surface;
  if (k.entry >= 0) base.reset(surface["defects"][static_cast<size_t>(k.entry)]);
  return Walk(base, k.path, k.path.size() - 1);
}

YAML::Node KnobValue(const YAML::Node& surface, const Knob& k, double v0, double v1) {
  YAML::Node value;
  switch (k.kind) {
    case KnobKind::kScalar:
      value = NumNode(v0);
      break;
    case KnobKind::kScaleDist: {
      // [c / r, c r], slid down below the cap with its ratio r² kept.
      const double r = std::exp(v1), hi = std::min(std::exp(v0) * r, k.cap);
      if (r < 1.0005) {
        value = NumNode(hi);
      } else {
        value["uniform"].push_back(NumNode(hi / (r * r)));
        value["uniform"].push_back(NumNode(hi));
        value.SetStyle(YAML::EmitterStyle::Flow);
      }
      break;
    }
    case KnobKind::kFractionDist: {
      const double a = std::clamp(v0 - v1, 0.0, 1.0), b = std::clamp(v0 + v1, 0.0, 1.0);
      if (b - a < 1e-4) {
        value = NumNode(0.5 * (a + b));
      } else {
        value["uniform"].push_back(NumNode(a));
        value["uniform"].push_back(NumNode(b));
        value.SetStyle(YAML::EmitterStyle::Flow);
      }
      break;
    }
  }
  (void)surface;
  return value;
}

// The variables of all knobs, each mapped to [0, 1].
struct Params {
  std::vector<Knob> knobs;
  // Offset of each knob's variables in the vector.
  std::vector<int> offset;
  int size = 0;
  void Add(Knob k) {
    offset.push_back(size);
    size += k.NumVars();
    knobs.push_back(std::move(k));
  }
  std::vector<double> Start() const {
    std::vector<double> x;
    for (const Knob& k : knobs) {
      x.push_back((k.start0 - k.lo0) / (k.hi0 - k.lo0));
      if (k.NumVars() == 2) x.push_back((k.start1 - k.lo1) / std::max(1e-12, k.hi1 - k.lo1));
    }
    for (double& v : x) v = std::clamp(v, 0.0, 1.0);
    return x;
  }
  // `surface` is a handle: Apply writes into the tree it shares with the caller.
  void Apply(YAML::Node surface,  // NOLINT(performance-unnecessary-value-param)
             const std::vector<double>& x) const {
    for (size_t i = 0; i < knobs.size(); ++i) {
      const Knob& k = knobs[i];
      const auto o = static_cast<size_t>(offset[i]);
      const double v0 = k.lo0 + x[o] * (k.hi0 - k.lo0);
      const double v1 = k.NumVars() == 2 ? k.lo1 + x[o + 1] * (k.hi1 - k.lo1) : k.start1;
      YAML::Node parent = KnobParent(surface, k);
      YAML::Node value = KnobValue(surface, k, v0, v1);
      if (parent.IsSequence()) {
        parent[static_cast<size_t>(std::stoul(k.path.back()))] = value;
      } else {
        parent[k.path.back()] = value;
      }
    }
  }
};

// ---------------------------------------------------------------------------
// Discovering an entry's fittable keys from the parameters its model records.

// Names of distribution keys that hold a fraction in [0, 1] (albedo and
// contrast keys of defect models without depth).
bool IsFractionKey(const std::string& key) {
  for (const char* word : {"darkness", "strength", "contrast", "opacity", "albedo"}) {
    if (key.find(word) != std::string::npos) return true;
  }
  return false;
}

bool IsScaleKey(const std::string& key) {
  return EndsWith(key, "_mm") || EndsWith(key, "_um") || EndsWith(key, "_mm2");
}

bool IsOrientationKey(const std::string& key) {
  return key == "angle_deg" ||
         (EndsWith(key, "angle_deg") && key.find("branch") == std::string::npos);
}

std::unique_ptr<dataset::Generator> MakeSurface(const YAML::Node& surface, uint64_t seed,
                                                const std::shared_ptr<const photo::InputSource>& in,
                                                const std::string& base_dir) {
  YAML::Emitter out;
  out << surface;
  const recipe::Dict section = recipe::Dict::Parse(out.c_str(), "<fit-defects candidate surface>");
  dataset::GeneratorContext ctx;
  ctx.seed = seed;
  ctx.base_dir = base_dir;
  auto gen = photo::MakePhotoGenerator("surface", section, ctx, in);
  section.ReportUnused();
  return gen;
}

// Whether `key: value` is accepted by the entry as a distribution.
bool AcceptsDist(const YAML::Node& entry, const std::string& key, double value) {
  YAML::Node e = YAML::Clone(entry);
  YAML::Node dist;
  dist["uniform"].push_back(value * 0.9);
  dist["uniform"].push_back(value * 1.1 + 1e-9);
  e[key] = dist;
  e.remove("weight");
  YAML::Emitter out;
  out << e;
  try {
    const recipe::Dict d = recipe::Dict::Parse(out.c_str(), "<fit-defects probe>");
    surface::ParseDefectEntry(d);
    d.ReportUnused();
    return true;
  } catch (const Error&) {
    return false;
  }
}

// Numeric parameters the model records for instances of `entry`, drawn
// `n` times: key → values.
std::map<std::string, std::vector<double>> DrawnParams(const YAML::Node& entry,
                                                       double pixel_size_um, int n) {
  YAML::Node e = YAML::Clone(entry);
  e.remove("weight");
  YAML::Emitter out;
  out << e;
  const recipe::Dict d = recipe::Dict::Parse(out.c_str(), "<fit-defects probe>");
  const surface::DefectEntry parsed = surface::ParseDefectEntry(d);
  std::map<std::string, std::vector<double>> values;
  // A plain grey image for models that read the background (edge defects).
  const cv::Mat image(512, 512, CV_32FC1, cv::Scalar(0.5f));
  for (int i = 0; i < n; ++i) {
    surface::DefectContext ctx;
    ctx.pixel_size_um = pixel_size_um;
    ctx.center_px = {256, 256};
    ctx.image_size = image.size();
    ctx.image = &image;
    ctx.outward = {1.0, 0.0};
    Rng rng(12345, static_cast<uint64_t>(i), Stream::kDefect);
    const surface::DefectInstance inst = parsed.model->Draw(ctx, rng);
    for (auto it = inst.params.begin(); it != inst.params.end(); ++it) {
      if (it.value().is_number()) values[it.key()].push_back(it.value().get<double>());
    }
  }
  return values;
}

// ---------------------------------------------------------------------------
// Type mapping.

const std::map<std::string, std::vector<std::string>>& Synonyms() {
  static const std::map<std::string, std::vector<std::string>> s = {
      {"break", {"chip"}},
      {"broken", {"chip"}},
      {"chip", {"chip"}},
      {"chipping", {"chip"}},
      {"uneven", {"stain"}},
      {"stain", {"stain"}},
      {"discoloration", {"stain"}},
      {"blowhole", {"blowhole", "pit"}},
      {"pore", {"blowhole", "pit"}},
      {"porosity", {"blowhole", "pit"}},
      {"hole", {"blowhole", "pit"}},
      {"pit", {"pit"}},
      {"pitting", {"pit"}},
      {"fray", {"fray"}},
      {"crack", {"crack"}},
      {"scratch", {"scratch"}},
      {"burr", {"burr"}},
      {"flash", {"burr"}},
      {"rust", {"corrosion"}},
      {"corrosion", {"corrosion"}},
  };
  return s;
}

// ---------------------------------------------------------------------------
// The search.

struct TypeState {
  std::string real_type;
  int entry = -1;
  std::string model_type;
  int photos = 0;
  StatSet real;
  // Real crops for the report.
  std::vector<cv::Mat> real_crops;
  // Normalisation of each objective statistic.
  std::vector<double> scale;
  // First sample index of this type (types draw from different base photos).
  int64_t first_index = 0;
  // The entry's knobs (indices into Params::knobs).
  std::vector<int> knobs;
};

struct Evaluation {
  double distance = 0.0;
  std::vector<double> per_stat;
  StatSet synth;
  std::vector<cv::Mat> crops;
  int missing = 0;
};

class Fitter {
 public:
  Fitter(const FitDefectsOptions& o, const YAML::Node& surface, std::vector<TypeState> types,
         Params params, std::shared_ptr<const photo::InputSource> input, std::string base_dir,
         double pixel_size_um)
      : o_(o),
        surface_(surface),
        types_(std::move(types)),
        params_(std::move(params)),
        input_(std::move(input)),
        base_dir_(std::move(base_dir)),
        pixel_size_um_(pixel_size_um),
        pool_(o.threads > 0 ? o.threads : HardwareThreads()) {
    stats_ = o.stats;
    stats_.pixel_size_um = pixel_size_um_;
  }

  const Params& params() const { return params_; }
  std::vector<TypeState>& types() { return types_; }
  int evaluations() const { return evaluations_; }

  // The surface section for parameters x.
  YAML::Node SurfaceAt(const std::vector<double>& x) const {
    YAML::Node s = YAML::Clone(surface_);
    params_.Apply(s, x);
    return s;
  }

  // Synthetic statistics of type t under parameters x (one evaluation).
  Evaluation Evaluate(size_t t, const std::vector<double>& x, int num_crops = 0) {
    ++evaluations_;
    const TypeState& ts = types_[t];
    YAML::Node s = SurfaceAt(x);
    // Only this type's entry, one instance per sample.
    YAML::Node entry = YAML::Clone(s["defects"][static_cast<size_t>(ts.entry)]);
    entry["count"] = 1;
    entry.remove("weight");
    YAML::Node one(YAML::NodeType::Sequence);
    one.push_back(entry);
    s["defects"] = one;
    s.remove("defect_free_fraction");
    Evaluation ev;
    std::unique_ptr<dataset::Generator> gen;
    try {
      gen = MakeSurface(s, o_.seed, input_, base_dir_);
    } catch (const Error& e) {
      // A candidate outside what the model accepts: worse than anything valid.
      FF_LOG(Debug) << "fit-defects: candidate rejected: " << e.Format();
      ev.distance = 100.0;
      return ev;
    }
    const int n = o_.samples_per_type;
    std::vector<std::vector<metrics::DefectStats>> per(static_cast<size_t>(n));
    std::vector<std::vector<cv::Mat>> crops(static_cast<size_t>(n));
    ParallelFor(pool_, 0, n, [&](int64_t k) {
      const dataset::Sample sample = gen->Generate(ts.first_index + k);
      cv::Mat all = cv::Mat::zeros(sample.image.size(), CV_8UC1);
      for (const cv::Mat& m : sample.masks) all |= m;
      for (const cv::Mat& m : sample.masks) {
        if (cv::countNonZero(m) < stats_.min_region_px) continue;
        per[static_cast<size_t>(k)].push_back(
            metrics::ComputeDefectStats(sample.image, m, stats_, all & ~m));
        if (k < num_crops && crops[static_cast<size_t>(k)].empty()) {
          crops[static_cast<size_t>(k)].push_back(metrics::DefectCrop(sample.image, m));
        }
      }
    });
    for (size_t k = 0; k < per.size(); ++k) {
      if (per[k].empty()) ++ev.missing;
      for (const metrics::DefectStats& st : per[k]) ev.synth.Add(st);
      for (cv::Mat& c : crops[k]) ev.crops.push_back(std::move(c));
    }
    ev.distance = Distance(ts, ev);
    return ev;
  }

  double Distance(const TypeState& ts, Evaluation& ev) const {
    const auto& stats = ObjectiveStats();
    double sum = 0.0, wsum = 0.0;
    ev.per_stat.clear();
    for (size_t j = 0; j < stats.size(); ++j) {
      const bool interior = ts.real.InteriorShapes();
      const double d = Wasserstein1(ts.real.Values(stats[j], interior),
                                    ev.synth.Values(stats[j], interior), ts.scale[j]);
      ev.per_stat.push_back(d);
      const double gross = stats[j].gross > 0 ? std::max(0.0, d - stats[j].gross) : 0.0;
      sum += stats[j].weight * (d + gross);
      wsum += stats[j].weight;
    }
    // Samples whose defect vanished (clipped, too shallow to leave a mask).
    const double missing = static_cast<double>(ev.missing) / std::max(1, o_.samples_per_type);
    return sum / wsum + 2.0 * missing;
  }

  // Mean distance over `which` types.
  double Objective(const std::vector<size_t>& which, const std::vector<double>& x) {
    double sum = 0.0;
    for (size_t t : which) sum += Evaluate(t, x).distance;
    return sum / static_cast<double>(which.size());
  }

  // Minimises over the variables `vars` (indices into x), starting at x.
  void Minimise(const std::string& stage, const std::vector<size_t>& which,
                const std::vector<int>& vars, int max_evals, std::vector<double>* x) {
    if (vars.empty() || max_evals < 3) return;
    const unsigned n = static_cast<unsigned>(vars.size());
    nlopt::opt opt(n >= 2 ? nlopt::LN_BOBYQA : nlopt::LN_NELDERMEAD, n);
    opt.set_lower_bounds(std::vector<double>(n, 0.0));
    opt.set_upper_bounds(std::vector<double>(n, 1.0));
    opt.set_maxeval(max_evals);
    opt.set_xtol_abs(1e-3);
    opt.set_initial_step(0.12);
    struct Ctx {
      Fitter* self;
      const std::vector<size_t>* which;
      const std::vector<int>* vars;
      std::vector<double> x;
      double best = std::numeric_limits<double>::infinity();
      std::vector<double> best_x;
      int evals = 0;
      std::string stage;
      int budget = 0;
      std::exception_ptr error;
    } ctx{this, &which, &vars, *x, 0, {}, 0, stage, max_evals, nullptr};
    ctx.best = std::numeric_limits<double>::infinity();
    opt.set_min_objective(
        [](unsigned m, const double* v, double*, void* data) -> double {
          auto* c = static_cast<Ctx*>(data);
          try {
            for (unsigned i = 0; i < m; ++i) c->x[static_cast<size_t>((*c->vars)[i])] = v[i];
            const double f = c->self->Objective(*c->which, c->x);
            ++c->evals;
            if (f < c->best) {
              c->best = f;
              c->best_x = c->x;
            }
            if (c->self->o_.progress && (c->evals % 10 == 0 || c->evals == 1)) {
              std::fprintf(stderr, "fit-defects: %s: evaluation %d/%d, distance %.4f (best %.4f)\n",
                           c->stage.c_str(), c->evals, c->budget, f, c->best);
            }
            return f;
          } catch (...) {
            c->error = std::current_exception();
            throw nlopt::forced_stop();
          }
        },
        &ctx);
    std::vector<double> v;
    v.reserve(vars.size());
    for (int i : vars) v.push_back((*x)[static_cast<size_t>(i)]);
    double f = 0;
    try {
      opt.optimize(v, f);
    } catch (const nlopt::roundoff_limited&) {
    } catch (const nlopt::forced_stop&) {
    } catch (const std::exception&) {
      // NLopt's own failures (e.g. a budget below what BOBYQA starts with)
      // leave the best point found so far.
      if (ctx.error) std::rethrow_exception(ctx.error);
    }
    if (ctx.error) std::rethrow_exception(ctx.error);
    if (!ctx.best_x.empty()) *x = ctx.best_x;
  }

  std::vector<int> VarsOf(const std::vector<int>& knobs) const {
    std::vector<int> vars;
    for (int k : knobs) {
      for (int i = 0; i < params_.knobs[static_cast<size_t>(k)].NumVars(); ++i) {
        vars.push_back(params_.offset[static_cast<size_t>(k)] + i);
      }
    }
    return vars;
  }

  // Moment matching of size: moves the type's length keys so that its median
  // area matches the real one, either all together (same shape, scaled) or
  // one key alone (a fray's depth alone makes it more compact, its length
  // alone more elongated), and keeps the candidate, or the unmoved start, with
  // the smallest full distance: a size match that changes the shape class
  // (a fray run round the outline as a ring) loses on solidity and elongation.
  // Evaluations: 1 + (1 + length keys) when there are two or more.
  void MatchSize(size_t t, int max_evals, std::vector<double>* x) {
    const TypeState& ts = types_[t];
    std::vector<int> lengths;
    for (int k : ts.knobs) {
      const Knob& knob = params_.knobs[static_cast<size_t>(k)];
      if (knob.length && knob.kind == KnobKind::kScaleDist) lengths.push_back(k);
    }
    if (lengths.empty() || max_evals < 2) return;
    const Evaluation ev = Evaluate(t, *x);
    const ObjectiveStat& area = ObjectiveStats().front();  // log area
    FF_CHECK(std::string(area.name) == "area_mm2" && area.log);
    const bool interior = ts.real.InteriorShapes();
    auto median = [&](const StatSet& s) {
      std::vector<double> v = s.Values(area, interior);
      if (v.empty()) return std::numeric_limits<double>::quiet_NaN();
      std::nth_element(v.begin(), v.begin() + static_cast<long>(v.size() / 2), v.end());
      return v[v.size() / 2];
    };
    const double real = median(ts.real), synth = median(ev.synth);
    if (!std::isfinite(real) || !std::isfinite(synth)) return;
    const double gap = real - synth;  // log area
    auto moved = [&](const std::vector<int>& which, double step) {
      std::vector<double> y = *x;
      for (int k : which) {
        const Knob& knob = params_.knobs[static_cast<size_t>(k)];
        auto& v = y[static_cast<size_t>(params_.offset[static_cast<size_t>(k)])];
        v = std::clamp(v + step / (knob.hi0 - knob.lo0), 0.0, 1.0);
      }
      return y;
    };
    // All together: log area ~ 2 log length; one alone: ~ 1 log length.
    std::vector<std::vector<double>> candidates = {moved(lengths, 0.5 * gap)};
    if (lengths.size() >= 2) {
      for (int k : lengths) candidates.push_back(moved({k}, gap));
    }
    double best = ev.distance;
    std::vector<double> best_x = *x;
    for (size_t i = 0; i < candidates.size() && static_cast<int>(i) + 1 < max_evals; ++i) {
      const double d = Evaluate(t, candidates[i]).distance;
      if (d < best) {
        best = d;
        best_x = candidates[i];
      }
    }
    *x = best_x;
  }

  const FitDefectsOptions& o_;
  YAML::Node surface_;
  std::vector<TypeState> types_;
  Params params_;
  std::shared_ptr<const photo::InputSource> input_;
  std::string base_dir_;
  double pixel_size_um_;
  metrics::DefectStatsOptions stats_;
  ThreadPool pool_;
  int evaluations_ = 0;
};

// Writes `node` as block YAML with `comments` (keyed by dotted path) after
// the values they describe.
void EmitWithComments(YAML::Emitter& out, const YAML::Node& node, const std::string& path,
                      const std::map<std::string, std::string>& comments) {
  auto has_comment_below = [&](const std::string& p) {
    const auto it = comments.lower_bound(p);
    return it != comments.end() && it->first.compare(0, p.size(), p) == 0;
  };
  if (node.IsMap() && (node.Style() != YAML::EmitterStyle::Flow || has_comment_below(path + "."))) {
    out << YAML::BeginMap;
    for (auto it = node.begin(); it != node.end(); ++it) {
      const std::string key = it->first.as<std::string>();
      std::string p = path;
      if (!p.empty()) p += ".";
      p += key;
      out << YAML::Key << key << YAML::Value;
      EmitWithComments(out, it->second, p, comments);
    }
    out << YAML::EndMap;
  } else if (node.IsSequence() && has_comment_below(path + "[")) {
    out << YAML::BeginSeq;
    for (size_t i = 0; i < node.size(); ++i) {
      EmitWithComments(out, node[i], path + "[" + std::to_string(i) + "]", comments);
    }
    out << YAML::EndSeq;
  } else {
    out << node;
  }
  const auto it = comments.find(path);
  if (it != comments.end()) out << YAML::Comment(it->second);
}

// Makes a relative input path of the recipe relative to the output's folder.
void Rebase(YAML::Node input, const std::string& key, const fs::path& from, const fs::path& to) {
  if (!input[key] || !input[key].IsScalar()) return;
  const std::string value = input[key].as<std::string>();
  if (value.empty() || fs::path(value).is_absolute()) return;
  const fs::path abs = fs::absolute(from / value).lexically_normal();
  const fs::path rel = abs.lexically_relative(fs::absolute(to).lexically_normal());
  input[key] = rel.empty() ? abs.string() : rel.string();
}

// The part's size, mm: the shorter side of the median photo (of up to 32
// spread over the input), of its foreground's bounding box where it has one.
// Length keys are capped by it; the median, not the smallest, so that one odd
// small photo does not cap the defects of all the others.
double PartSizeMm(const photo::InputSource& input, double pixel_size_um) {
  const int64_t n = std::max<int64_t>(1, static_cast<int64_t>(input.files().size()));
  const int64_t take = std::min<int64_t>(n, 32);
  std::vector<double> sides;
  for (int64_t i = 0; i < take; ++i) {
    const photo::BaseImage b = input.Load(i * n / take);
    cv::Rect box(0, 0, b.linear.cols, b.linear.rows);
    if (!b.foreground.empty() && cv::countNonZero(b.foreground) > 0) {
      box = cv::boundingRect(b.foreground);
    }
    sides.push_back(std::min(box.width, box.height) * pixel_size_um / 1000.0);
  }
  std::nth_element(sides.begin(), sides.begin() + static_cast<long>(sides.size() / 2), sides.end());
  return sides[sides.size() / 2];
}

// Axial (mod 180°) mean and concentration of orientations in degrees.
void AxialMean(const std::vector<double>& deg, double* mean_deg, double* resultant) {
  double c = 0, s = 0;
  for (double d : deg) {
    const double a = 2.0 * d * std::numbers::pi / 180.0;
    c += std::cos(a);
    s += std::sin(a);
  }
  const double n = std::max<double>(1.0, static_cast<double>(deg.size()));
  *resultant = std::hypot(c, s) / n;
  double m = 0.5 * std::atan2(s, c) * 180.0 / std::numbers::pi;
  if (m < 0) m += 180.0;
  *mean_deg = m;
}

}  // namespace

void FitDefectsOptions::Check() const {
  FF_CHECK_OPTION(!recipe_path.empty(), "recipe", "give the recipe to fit");
  FF_CHECK_OPTION(!real_path.empty(), "real", "give the real defects with --real DIR");
  FF_CHECK_OPTION(!output_path.empty(), "output", "give the fitted recipe to write with -o");
  FF_CHECK_OPTION(budget >= 1 && budget <= 100000, "budget", "use --budget 1..100000");
  FF_CHECK_OPTION(samples_per_type >= 4 && samples_per_type <= 10000, "samples_per_type",
                  "use --samples-per-type 4..10000");
  FF_CHECK_OPTION(real_pixel_size_um >= 0, "real_pixel_size_um",
                  "give the real photos' pixel size in µm (0 = the recipe's)");
  FF_CHECK_OPTION(threads >= 0 && threads <= 1024, "threads", "use --threads 0..1024");
  stats.Check();
}

double Wasserstein1(std::vector<double> a, std::vector<double> b, double scale,
                    double empty_penalty) {
  if (a.empty()) return 0.0;
  if (b.empty()) return empty_penalty;
  std::sort(a.begin(), a.end());
  std::sort(b.begin(), b.end());
  auto q = [](const std::vector<double>& v, double u) {
    const double pos = u * static_cast<double>(v.size()) - 0.5;
    if (pos <= 0) return v.front();
    const auto i = static_cast<size_t>(pos);
    if (i + 1 >= v.size()) return v.back();
    const double t = pos - static_cast<double>(i);
    return (1 - t) * v[i] + t * v[i + 1];
  };
  constexpr int kGrid = 64;
  double sum = 0.0;
  for (int g = 0; g < kGrid; ++g) {
    const double u = (g + 0.5) / kGrid;
    sum += std::fabs(q(a, u) - q(b, u));
  }
  return sum / kGrid / std::max(scale, 1e-12);
}

std::map<std::string, std::string> MapRealTypes(const std::vector<std::string>& real_types,
                                                const std::vector<std::string>& registered,
                                                const std::vector<std::string>& overrides) {
  auto is_registered = [&](const std::string& t) {
    return std::find(registered.begin(), registered.end(), t) != registered.end();
  };
  std::map<std::string, std::string> forced;
  for (const std::string& o : overrides) {
    const auto eq = o.find('=');
    if (eq == std::string::npos || eq == 0 || eq + 1 == o.size()) {
      throw Error("malformed --map '" + o + "'", "--map", "write --map RealType=defect_type");
    }
    const std::string real = o.substr(0, eq), type = o.substr(eq + 1);
    if (type != "none" && !is_registered(type)) {
      const Error unknown = UnknownNameError("defect type", type, registered, "--map",
                                             "use one of " + JoinOr(registered) + ", or none");
      throw Error("--map " + o + ": " + unknown.what_text(), unknown.where(), unknown.fix());
    }
    forced[Lower(real)] = type;
  }
  std::map<std::string, std::string> out;
  for (const std::string& real : real_types) {
    const std::string key = Lower(real);
    std::string type;
    if (const auto it = forced.find(key); it != forced.end()) {
      type = it->second == "none" ? "" : it->second;
    } else if (is_registered(key)) {
      type = key;
    } else if (const auto s = Synonyms().find(key); s != Synonyms().end()) {
      for (const std::string& cand : s->second) {
        if (is_registered(cand)) {
          type = cand;
          break;
        }
      }
    }
    out[real] = type;
  }
  return out;
}

std::string VisibilityWarning(double auroc, const std::string& what, bool tiled) {
  const std::optional<std::string> w = metrics::VisibilityWarning(auroc, tiled);
  return w ? "warning: " + what + ": " + *w : std::string();
}

FitDefectsResult RunFitDefects(const FitDefectsOptions& options) {
  options.Check();
  const auto t0 = std::chrono::steady_clock::now();
  FitDefectsResult result;

  // The recipe: route 1 only.
  const recipe::Recipe rc = recipe::LoadRecipe(options.recipe_path);
  if (rc.generator != "surface") {
    throw Error(
        "fit-defects fits route-1 recipes (generator: surface); this recipe uses generator: " +
            rc.generator,
        rc.root.LocationOf("generator"),
        "start from a surface recipe (docs/recipe-surface.md, examples/surface_example.yaml)");
  }
  // Builds the plan once: a recipe that does not validate is an error here,
  // not in the middle of the search.
  const pipeline::Plan plan = pipeline::BuildPlan(rc);
  const std::shared_ptr<const photo::InputSource> input =
      photo::InputFromRecipe(rc.root, rc.base_dir, rc.seed);
  const double pixel_size_um = input->options().pixel_size_um;
  YAML::Node root = YAML::Load(rc.text);
  YAML::Node surface = root["surface"];
  if (!surface || !surface.IsMap()) {
    root["surface"] = YAML::Node(YAML::NodeType::Map);
    surface.reset(root["surface"]);
  }
  if (!surface["defects"]) {
    YAML::Node def;
    def["type"] = "corrosion";
    surface["defects"].push_back(def);
  }
  YAML::Node defects = surface["defects"];

  // The real defects.
  const dataset::RealDefectSet real = dataset::ReadRealDefects(options.real_path);
  if (real.items.empty()) {
    throw Error("no real defects in " + options.real_path, options.real_path,
                "give photos with non-empty masks (DIR/<type>/NAME.png + NAME_mask.png)");
  }
  const std::vector<std::string> registered = surface::DefectModelNames();
  const auto mapping = MapRealTypes(real.types, registered, options.map);

  metrics::DefectStatsOptions real_stats = options.stats;
  real_stats.pixel_size_um =
      options.real_pixel_size_um > 0 ? options.real_pixel_size_um : pixel_size_um;
  std::vector<TypeState> types;
  std::vector<bool> used(defects.size(), false);
  std::map<std::string, std::string> comments;
  const int total_photos = static_cast<int>(real.items.size());
  for (const std::string& rt : real.types) {
    const std::string& model = mapping.at(rt);
    if (model.empty()) {
      result.unmodelled.push_back(rt);
      std::fprintf(stderr,
                   "fit-defects: real type '%s' (%zu photos) is not modelled by any defect type "
                   "(%s); it is left out of the fit (map it with --map %s=TYPE)\n",
                   rt.c_str(), real.OfType(rt).size(), JoinOr(registered).c_str(), rt.c_str());
      continue;
    }
    TypeState ts;
    ts.real_type = rt;
    ts.model_type = model;
    // The first unused entry of that type, else a new one.
    for (size_t e = 0; e < defects.size(); ++e) {
      if (!used[e] && defects[e]["type"] && defects[e]["type"].as<std::string>() == model) {
        ts.entry = static_cast<int>(e);
        break;
      }
    }
    if (ts.entry < 0) {
      YAML::Node entry;
      entry["type"] = model;
      defects.push_back(entry);
      used.push_back(false);
      ts.entry = static_cast<int>(defects.size()) - 1;
      comments["surface.defects[" + std::to_string(ts.entry) + "].type"] =
          "added by fit-defects for the real type " + rt;
    }
    used[static_cast<size_t>(ts.entry)] = true;
    for (const dataset::RealDefect* d : real.OfType(rt)) {
      const dataset::RealDefectPixels px = dataset::LoadRealDefect(*d);
      ++ts.photos;
      for (const cv::Mat& region : metrics::SplitDefectRegions(px.mask, real_stats)) {
        ts.real.Add(metrics::ComputeDefectStats(px.linear, region, real_stats, px.mask & ~region));
        if (ts.real_crops.size() < 8)
          ts.real_crops.push_back(metrics::DefectCrop(px.linear, region));
      }
    }
    if (ts.real.rows.empty()) continue;
    types.push_back(std::move(ts));
  }
  if (types.empty()) {
    throw Error("none of the real types (" + JoinOr(real.types) + ") is modelled by a defect type",
                options.real_path,
                "map them with --map REAL=TYPE (types: " + JoinOr(registered) + ")");
  }

  // Normalisation: the real spread of each statistic, floored.
  for (TypeState& ts : types) {
    for (const ObjectiveStat& st : ObjectiveStats()) {
      const bool interior = ts.real.InteriorShapes();
      ts.scale.push_back(std::max(st.floor, Spread(ts.real.Values(st, interior))));
    }
  }

  // The knobs: each entry's distribution keys, then the shading.
  Params params;
  const int num_images = std::max<int>(1, static_cast<int>(input->files().size()));
  const double part_mm = PartSizeMm(*input, pixel_size_um);
  for (size_t t = 0; t < types.size(); ++t) {
    TypeState& ts = types[t];
    ts.first_index = static_cast<int64_t>(t) * options.samples_per_type % num_images;
    const YAML::Node entry = defects[static_cast<size_t>(ts.entry)];
    const auto drawn = DrawnParams(entry, pixel_size_um, 64);
    for (const auto& [key, values] : drawn) {
      if (key == "count" || values.empty()) continue;
      const auto [mn, mx] = std::minmax_element(values.begin(), values.end());
      const bool orientation = IsOrientationKey(key);
      // Counts (vertices, nuclei, steps) change the kind of shape, not its
      // size or darkness: left to the user.
      const bool integral =
          std::all_of(values.begin(), values.end(), [](double v) { return v == std::round(v); });
      if (integral && !IsScaleKey(key) && !orientation) continue;
      if (*mn < 0 && !orientation) continue;  // signed keys (curvature): shape, not size
      if (!AcceptsDist(entry, key, std::max(1e-3, std::fabs(*mn) + 1e-3))) continue;
      if (orientation) {
        // Closed form: real orientations of elongated defects.
        std::vector<double> deg;
        const int je = StatIndex("elongation"), jo = StatIndex("orientation_deg");
        for (const auto& r : ts.real.rows) {
          if (r[static_cast<size_t>(je)] >= 2.0) deg.push_back(r[static_cast<size_t>(jo)]);
        }
        if (deg.size() < 3) continue;
        double mean = 0, resultant = 0;
        AxialMean(deg, &mean, &resultant);
        YAML::Node value;
        std::string why;
        if (resultant < 0.5) {
          value["uniform"].push_back(0);
          value["uniform"].push_back(180);
          why = "real orientations spread evenly (axial resultant " + Num(resultant) + ")";
        } else {
          const double sigma = std::sqrt(-2.0 * std::log(std::max(resultant, 1e-9))) / 2.0 * 180.0 /
                               std::numbers::pi;
          const double w = std::clamp(std::sqrt(3.0) * sigma, 5.0, 90.0);
          value["uniform"].push_back(NumNode(mean - w));
          value["uniform"].push_back(NumNode(mean + w));
          why = "real orientations: axial mean " + Num(mean) + " deg, resultant " + Num(resultant);
        }
        value.SetStyle(YAML::EmitterStyle::Flow);
        const std::string path = "surface.defects[" + std::to_string(ts.entry) + "]." + key;
        result.fitted.push_back({path, Flow(entry[key]), Flow(value), why});
        comments[path] = "fitted: " + why + "; was " + Flow(entry[key]);
        defects[static_cast<size_t>(ts.entry)][key] = value;
        continue;
      }
      Knob k;
      k.entry = ts.entry;
      k.path = {key};
      k.length = EndsWith(key, "_mm");
      const bool fraction =
          *mn >= 0 && *mx <= 1 && (IsFractionKey(key) || !AcceptsDist(entry, key, 1.5));
      if (!fraction && *mn > 0) {
        // A positive size, depth or ratio: {uniform: [c / r, c r]}; the spread
        // r is fitted for keys with a length unit, kept for the others.
        k.kind = KnobKind::kScaleDist;
        const double c = std::sqrt(*mn * *mx), r = std::sqrt(*mx / *mn);
        k.start0 = std::log(c);
        k.start1 = std::log(std::max(1.0, r));
        k.fit_spread = IsScaleKey(key);
        // As far as the model accepts, up to 30x either way.
        double up = 1.0, down = 1.0;
        for (double f : {30.0, 10.0, 4.0, 2.0, 1.25}) {
          if (AcceptsDist(entry, key, *mx * f / 1.1)) {
            up = f;
            break;
          }
        }
        for (double f : {30.0, 10.0, 4.0, 2.0, 1.25}) {
          if (AcceptsDist(entry, key, *mn / f / 0.9)) {
            down = f;
            break;
          }
        }
        k.lo0 = std::log(c / down);
        k.hi0 = std::log(c * up);
        if (k.length) {
          k.cap = part_mm;
          k.hi0 = std::min(k.hi0, std::log(part_mm));
          k.lo0 = std::min(k.lo0, k.hi0 - std::log(4.0));
        }
        k.lo1 = 0.0;
        k.hi1 = std::log(4.0);
        if (k.hi0 - k.lo0 < 1e-6) continue;
        k.why = (IsScaleKey(key) ? "size/depth of " : "shape/darkness of ") + ts.real_type;
      } else if (fraction) {
        // A fraction in [0, 1] (darkness, occlusion, gain): its centre, the
        // half-width kept.
        k.kind = KnobKind::kFractionDist;
        k.start0 = 0.5 * (*mn + *mx);
        k.start1 = 0.5 * (*mx - *mn);
        k.fit_spread = false;
        k.lo0 = 0;
        k.hi0 = AcceptsDist(entry, key, 1.0 / 1.1) ? 1.0 : *mx;
        k.lo1 = 0;
        k.hi1 = 0.3;
        k.why = "darkness/contrast of " + ts.real_type;
      } else {
        continue;
      }
      ts.knobs.push_back(static_cast<int>(params.knobs.size()));
      params.Add(std::move(k));
    }
    // The corrosion-product tint's strength (darkness), when the entry has one.
    if (entry["tint"] && entry["tint"].IsMap()) {
      Knob k;
      k.entry = ts.entry;
      k.path = {"tint", "strength"};
      k.start0 = entry["tint"]["strength"] ? entry["tint"]["strength"].as<double>() : 0.7;
      k.lo0 = 0;
      k.hi0 = 1;
      k.why = "tint (darkness) of " + ts.real_type;
      ts.knobs.push_back(static_cast<int>(params.knobs.size()));
      params.Add(std::move(k));
    }
  }
  std::vector<int> shading_knobs;
  if (options.fit_shading) {
    auto add = [&](std::vector<std::string> path, double start, double lo, double hi) {
      Knob k;
      k.path = std::move(path);
      k.start0 = std::clamp(start, lo, hi);
      k.lo0 = lo;
      k.hi0 = hi;
      k.why = "contrast of all types (shading)";
      shading_knobs.push_back(static_cast<int>(params.knobs.size()));
      params.Add(std::move(k));
    };
    YAML::Node lights = surface["lights"];
    if (!lights || !lights.IsSequence() || lights.size() == 0) {
      YAML::Node light;
      light["azimuth_deg"] = 30;
      light["elevation_deg"] = 20;
      light["intensity"] = 1;
      light.SetStyle(YAML::EmitterStyle::Flow);
      surface["lights"].push_back(light);
      lights.reset(surface["lights"]);
    }
    for (size_t i = 0; i < lights.size(); ++i) {
      if (!lights[i]["azimuth_deg"]) lights[i]["azimuth_deg"] = 30;
      if (!lights[i]["elevation_deg"]) lights[i]["elevation_deg"] = 20;
      const double az = lights[i]["azimuth_deg"].as<double>();
      const double el = lights[i]["elevation_deg"].as<double>();
      add({"lights", std::to_string(i), "elevation_deg"}, el, 5.0, 90.0);
      add({"lights", std::to_string(i), "azimuth_deg"}, az, az - 180.0, az + 180.0);
    }
    auto scalar = [&](const char* key, double def) {
      return surface[key] ? surface[key].as<double>() : def;
    };
    add({"ambient"}, scalar("ambient", 0.08), 0.0, 0.6);
    add({"diffuse"}, scalar("diffuse", 0.75), 0.05, 1.5);
    add({"specular"}, scalar("specular", 0.25), 0.0, 1.5);
  }

  Fitter fitter(options, surface, std::move(types), std::move(params), input, rc.base_dir,
                pixel_size_um);
  std::vector<size_t> all;
  all.reserve(fitter.types().size());
  for (size_t t = 0; t < fitter.types().size(); ++t) all.push_back(t);
  const std::vector<double> x0 = fitter.params().Start();
  std::vector<double> x = x0;

  // Before: the recipe as given.
  std::vector<Evaluation> before;
  before.reserve(all.size());
  for (size_t t : all) before.push_back(fitter.Evaluate(t, x0, 8));
  const int num_types = static_cast<int>(all.size());
  // Moment matching of sizes first (up to 2 + length keys evaluations per
  // type, at most an eighth of the budget), then BOBYQA per entry, on the
  // shading, per entry again.
  const int match_evals =
      std::max(2, options.budget / 8 / std::max<int>(1, static_cast<int>(all.size())));
  for (size_t t : all) {
    fitter.MatchSize(t, std::min(match_evals, options.budget - fitter.evaluations()), &x);
  }
  const int left = std::max(0, options.budget - fitter.evaluations() - num_types);
  const int shading =
      options.fit_shading ? static_cast<int>(0.3 * left / std::max(1, num_types)) : 0;
  const int per_type =
      static_cast<int>((options.fit_shading ? 0.35 : 0.5) * left / std::max(1, num_types));
  for (int round = 0; round < 2; ++round) {
    for (size_t t : all) {
      TypeState& ts = fitter.types()[t];
      fitter.Minimise(ts.real_type + (round == 0 ? " (1/2)" : " (2/2)"), {t},
                      fitter.VarsOf(ts.knobs), per_type, &x);
    }
    if (round == 0) fitter.Minimise("shading", all, fitter.VarsOf(shading_knobs), shading, &x);
  }

  // After.
  std::vector<Evaluation> after;
  after.reserve(all.size());
  for (size_t t : all) after.push_back(fitter.Evaluate(t, x, 8));

  // The fitted recipe: values, type mix, comments.
  YAML::Node fitted_surface = fitter.SurfaceAt(x);
  const Params& params_ref = fitter.params();
  for (size_t i = 0; i < params_ref.knobs.size(); ++i) {
    const Knob& k = params_ref.knobs[i];
    const YAML::Node was = KnobParent(YAML::Clone(surface), k)[k.path.back()];
    const YAML::Node now = KnobParent(fitted_surface, k)[k.path.back()];
    const std::string label = k.Label();
    const std::string b = Flow(was), a = Flow(now);
    result.fitted.push_back({label, b, a, k.why});
    comments[label] = "fitted to the " + k.why + "; was " + b;
  }
  YAML::Node fitted_defects = fitted_surface["defects"];
  std::vector<double> weight(fitted_defects.size(), 0.0);
  for (const TypeState& ts : fitter.types()) {
    weight[static_cast<size_t>(ts.entry)] += static_cast<double>(ts.photos) / total_photos;
  }
  for (size_t e = 0; e < fitted_defects.size(); ++e) {
    const std::string label = "surface.defects[" + std::to_string(e) + "].weight";
    const std::string b = Flow(fitted_defects[e]["weight"]);
    fitted_defects[e]["weight"] = NumNode(weight[e]);
    std::string why =
        weight[e] > 0 ? "share of the real photos of this type" : "no real photos of this type";
    result.fitted.push_back({label, b, Num(weight[e]), "type mix: " + why});
    std::string& comment = comments[label];
    comment = "fitted type mix: ";
    comment.append(why)
        .append(" (each defective sample takes one entry by weight); was ")
        .append(b);
  }
  root["surface"] = fitted_surface;
  const fs::path out_path(options.output_path);
  const fs::path out_dir = out_path.has_parent_path() ? out_path.parent_path() : fs::path(".");
  if (root["input"]) {
    for (const char* key : {"images", "roi_mask"}) Rebase(root["input"], key, rc.base_dir, out_dir);
  }

  for (size_t t : all) {
    const TypeState& ts = fitter.types()[t];
    TypeComparison c;
    c.real_type = ts.real_type;
    c.model_type = ts.model_type;
    c.entry = ts.entry;
    c.num_photos = ts.photos;
    c.share = static_cast<double>(ts.photos) / total_photos;
    c.real = ts.real.rows;
    c.before = before[t].synth.rows;
    c.after = after[t].synth.rows;
    c.distance_before = before[t].distance;
    c.distance_after = after[t].distance;
    c.stat_distance_before = before[t].per_stat;
    c.stat_distance_after = after[t].per_stat;
    result.distance_before += c.distance_before;
    result.distance_after += c.distance_after;
    result.types.push_back(std::move(c));
  }
  for (const ObjectiveStat& st : ObjectiveStats()) result.objective_stats.push_back(st.name);

  std::ostringstream header;
  header << "# Fitted by flawforge fit-defects to " << total_photos << " real defect photos ("
         << fs::path(options.real_path).filename().string() << "): ";
  for (size_t t = 0; t < result.types.size(); ++t) {
    const TypeComparison& c = result.types[t];
    header << (t ? ", " : "") << c.real_type << " -> " << c.model_type << " (distance "
           << Num(c.distance_before) << " -> " << Num(c.distance_after) << ")";
  }
  header << ".\n";
  if (!result.unmodelled.empty()) {
    header << "# Not modelled by any defect type (left out): " << JoinOr(result.unmodelled)
           << ".\n";
  }
  header << "# Source recipe: " << fs::path(options.recipe_path).filename().string()
         << "; fitted keys carry a comment with their value before.\n";
  YAML::Emitter out;
  out.SetIndent(2);
  EmitWithComments(out, root, "", comments);
  result.fitted_yaml = header.str() + out.c_str() + "\n";
  // The fitted recipe must be what `generate` reads.
  pipeline::BuildPlan(
      recipe::ParseRecipe(result.fitted_yaml, options.output_path, out_dir.string()));
  WriteFileAtomic(out_path, result.fitted_yaml);

  result.evaluations = fitter.evaluations();
  result.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  result.report_path =
      options.report_path.empty() ? (out_dir / "fit_report.html").string() : options.report_path;
  FitReportInput report;
  report.result = &result;
  report.recipe_name = fs::path(options.recipe_path).filename().string();
  report.real_name = fs::path(options.real_path).filename().string();
  for (size_t t : all) {
    report.real_crops.push_back(fitter.types()[t].real_crops);
    report.before_crops.push_back(before[t].crops);
    report.after_crops.push_back(after[t].crops);
  }
  WriteFileAtomic(result.report_path, RenderFitReportHtml(report));
  return result;
}

}  // namespace flawforge::fit
