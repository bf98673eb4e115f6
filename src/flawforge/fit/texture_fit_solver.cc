// One pixel of fit-textures: for a roughness and metallic the model is
// affine in the base colour, so the colour has a closed form (ridge least
// squares toward the prior); roughness and metallic are searched on a grid,
// then refined by golden-section search.
#include <algorithm>
#include <limits>
#include <vector>

#include "flawforge/fit/texture_fit_internal.h"

namespace flawforge::fit::texture_fit_internal {
namespace {

class PixelSolver {
 public:
  PixelSolver(const render::Material& material, const PixelProblem& problem, double lambda)
      : material_(material), p_(problem), lambda_(lambda) {}

  // The best base colour for a given roughness and metallic, and its cost.
  PixelFit Solve(float roughness, float metallic) const {
    const size_t n = p_.terms.size();
    Rgb num = static_cast<float>(lambda_) * p_.prior_color;
    Rgb den = Rgb::Constant(static_cast<float>(lambda_));
    a_.resize(n);
    b_.resize(n);
    render::ShadingOverrides o;
    o.has_base_color = o.has_roughness = o.has_metallic = true;
    o.roughness = roughness;
    o.metallic = metallic;
    o.base_color = Rgb::Zero();
    const render::Bsdf black = render::MakeBsdf(material_, &o);
    o.base_color = Rgb::Ones();
    const render::Bsdf white = render::MakeBsdf(material_, &o);
    for (size_t k = 0; k < n; ++k) {
      Rgb a = Rgb::Zero(), one = Rgb::Zero();
      for (const LightTerm& t : p_.terms[k]) {
        a += black.Eval(p_.wo, t.wi) * t.weight;
        one += white.Eval(p_.wo, t.wi) * t.weight;
      }
      a_[k] = a;
      b_[k] = one - a;
      num += p_.use[k] * b_[k] * (p_.target[k] - a);
      den += p_.use[k] * b_[k] * b_[k];
    }
    PixelFit fit;
    fit.roughness = roughness;
    fit.metallic = metallic;
    fit.color = (num / den).cwiseMax(0.0f).cwiseMin(1.0f);
    double cost = 0.0;
    for (size_t k = 0; k < n; ++k) {
      const Rgb r = a_[k] + b_[k] * fit.color - p_.target[k];
      cost += static_cast<double>((p_.use[k] * r * r).sum());
    }
    cost += lambda_ * static_cast<double>((fit.color - p_.prior_color).square().sum());
    cost += lambda_ * (Sqr(roughness - p_.prior_roughness) + Sqr(metallic - p_.prior_metallic));
    fit.cost = cost;
    return fit;
  }

 private:
  static double Sqr(double x) { return x * x; }
  const render::Material& material_;
  const PixelProblem& p_;
  double lambda_;
  mutable std::vector<Rgb> a_, b_;
};

// Golden-section search of f over [lo, hi]; returns the best evaluated fit.
template <typename F>
PixelFit Golden(F f, float lo, float hi, int iterations, PixelFit best) {
  constexpr float kInvPhi = 0.6180339887f;
  float a = lo, b = hi;
  float c = b - kInvPhi * (b - a), d = a + kInvPhi * (b - a);
  PixelFit fc = f(c), fd = f(d);
  for (int i = 0; i < iterations; ++i) {
    if (fc.cost < fd.cost) {
      b = d;
      d = c;
      fd = fc;
      c = b - kInvPhi * (b - a);
      fc = f(c);
    } else {
      a = c;
      c = d;
      fc = fd;
      d = a + kInvPhi * (b - a);
      fd = f(d);
    }
  }
  for (const PixelFit& x : {fc, fd}) {
    if (x.cost < best.cost) best = x;
  }
  return best;
}

}  // namespace

PixelFit SolvePixel(const render::Material& material, const PixelProblem& problem,
                    const TextureFitOptions& options) {
  const PixelSolver solver(material, problem, options.prior_weight);
  const bool has_roughness = material.type != render::MaterialType::kLambert;
  const bool fit_metallic =
      options.fit_metallic && material.type == render::MaterialType::kPrincipled;
  if (!has_roughness) return solver.Solve(problem.prior_roughness, problem.prior_metallic);

  const int nr = options.roughness_steps;
  const float r_lo = options.roughness_min;
  const float r_step = (1.0f - r_lo) / static_cast<float>(nr - 1);
  const int nm = fit_metallic ? options.metallic_steps : 1;
  PixelFit best;
  best.cost = std::numeric_limits<double>::infinity();
  for (int im = 0; im < nm; ++im) {
    const float m =
        fit_metallic ? static_cast<float>(im) / static_cast<float>(nm - 1) : problem.prior_metallic;
    for (int ir = 0; ir < nr; ++ir) {
      const PixelFit f = solver.Solve(r_lo + r_step * static_cast<float>(ir), m);
      if (f.cost < best.cost) best = f;
    }
  }
  // Refine roughness around the best grid point, then metallic at that roughness.
  const float m_best = best.metallic;
  best = Golden([&](float r) { return solver.Solve(r, m_best); },
                std::max(r_lo, best.roughness - r_step), std::min(1.0f, best.roughness + r_step),
                options.refine_iterations, best);
  if (fit_metallic) {
    const float m_step = 1.0f / static_cast<float>(nm - 1);
    const float r_best = best.roughness;
    best = Golden([&](float m) { return solver.Solve(r_best, m); },
                  std::max(0.0f, best.metallic - m_step), std::min(1.0f, best.metallic + m_step),
                  options.refine_iterations, best);
  }
  return best;
}

}  // namespace flawforge::fit::texture_fit_internal
