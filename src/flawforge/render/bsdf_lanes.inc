// The lane functions of bsdf_lanes.h, included there three times: into
// namespace lanes (built for the including file's target, baseline x86-64),
// into lanes::avx2 (built for AVX2) and into lanes::v4 (x86-64-v4, AVX-512;
// for the 16-lane callers), between FF_TARGET_BEGIN / FF_TARGET_END. GCC
// optimises and lowers a function for its own target before inlining it,
// so a template meant for 16 lanes must be defined for AVX-512 itself:
// built for baseline x86-64, its comparisons' masks come out lane by lane
// (~400 scalar instructions each). No #include here: the names are the
// enclosing namespace's (F8, F16, MaskOf, GgxF82Lobe, IsoF82View,
// GgxDistribution). Calls between these functions with a class argument
// name the function in parentheses, (F82TintTimes)(p, ...), since
// argument-dependent lookup would also find the copy in lanes.
// NOLINT(build/header_guard): included more than once on purpose.

template <class F>
FF_ALWAYS_INLINE F Broadcast(float v) {
  return F{} + v;
}
// A vector of floats / ints from p (any alignment), and back.
template <class V, class T>
FF_ALWAYS_INLINE V Load(const T* p) {
  V v;
  std::memcpy(&v, p, sizeof v);
  return v;
}
template <class T, class V>
FF_ALWAYS_INLINE void Store(T* p, V v) {
  static_assert(sizeof(T) == 4);
  std::memcpy(p, &v, sizeof v);
}

// Lane masks of comparisons, -1 where a OP b, else 0.
template <class F>
FF_ALWAYS_INLINE MaskOf<F> Gt(F a, F b) {
  return a > b ? MaskOf<F>{} - 1 : MaskOf<F>{};
}
template <class F>
FF_ALWAYS_INLINE MaskOf<F> Lt(F a, F b) {
  return a < b ? MaskOf<F>{} - 1 : MaskOf<F>{};
}
template <class F>
FF_ALWAYS_INLINE MaskOf<F> Le(F a, F b) {
  return a <= b ? MaskOf<F>{} - 1 : MaskOf<F>{};
}

// Lane-wise sqrt: one vsqrtps of the vector's width where errno is off
// (-fno-math-errno on the files that include this: CMakeLists.txt), else a
// sqrtf per lane; IEEE's correctly rounded root either way.
template <class F>
FF_ALWAYS_INLINE F Sqrt(F v) {
  F r;
  for (int i = 0; i < kLanesOf<F>; ++i) r[i] = __builtin_sqrtf(v[i]);
  return r;
}

// Smith's Λ(w) of GgxDistribution::Lambda, lane-wise (the same operations).
template <class F>
FF_ALWAYS_INLINE F Lambda(const GgxDistribution& g, F x, F y, F z) {
  const float cr = g.cos_rotation, sr = g.sin_rotation;
  const F bx = cr * x + sr * y, by = -sr * x + cr * y;
  const F z2 = z * z;
  const F sx = bx * g.alpha_x, sy = by * g.alpha_y;
  const F a2_tan2 = (sx * sx + sy * sy) / z2;
  return z2 == Broadcast<F>(0.0f) ? Broadcast<F>(1e30f) : 0.5f * (Sqrt(1.0f + a2_tan2) - 1.0f);
}

// rgb = FresnelF82Tint(cos_h) · mf per channel where ok, else 0.
template <class F, class I>
FF_ALWAYS_INLINE void F82TintTimes(const GgxF82Lobe& p, F cos_h, F mf, I ok, F rgb[3]) {
  const F zero = Broadcast<F>(0.0f), one = Broadcast<F>(1.0f);
  const F mu = cos_h < zero ? zero : (one < cos_h ? one : cos_h);
  const F m = one - mu;
  const F m5 = ((m * m) * (m * m)) * m;
  const F t = mu * (m5 * m);
  for (int ch = 0; ch < 3; ++ch) {
    F v = (p.f0[ch] + (1.0f - p.f0[ch]) * m5) - p.dip[ch] * t;
    v = v < zero ? zero : v;
    v = one < v ? one : v;
    rgb[ch] = ok ? v * mf : zero;
  }
}

// The lobe's value for (wo, wi) pairs, lane-wise; lanes with wi.z ≤ 0 or a
// degenerate half vector give 0 (the caller handles wo.z ≤ 0).
template <class F>
FF_ALWAYS_INLINE void GgxF82Lanes(const GgxF82Lobe& p, F wox, F woy, F woz, F lambda_o, F x, F y,
                                  F z, F rgb[3]) {
  using I = MaskOf<F>;
  const F zero = Broadcast<F>(0.0f), one = Broadcast<F>(1.0f);
  const GgxDistribution& g = p.ggx;
  const float cr = g.cos_rotation, sr = g.sin_rotation;
  // HalfVector: wm = (wo + wi) / |wo + wi|.
  const F hx = wox + x, hy = woy + y, hz = woz + z;
  const F len = Sqrt(hx * hx + (hy * hy + hz * hz));
  const I ok = Gt(z, zero) & Gt(len, Broadcast<F>(1e-7f));
  const F mx = hx / len, my = hy / len, mz = hz / len;
  const F cos_h = wox * mx + (woy * my + woz * mz);
  // D(wm), in the anisotropy axes.
  const F ax = cr * mx + sr * my, ay = -sr * mx + cr * my;
  const F tx = ax / g.alpha_x, ty = ay / g.alpha_y;
  const F e = (tx * tx + ty * ty) + mz * mz;
  const float pi_axy = kPi * g.alpha_x * g.alpha_y;
  const F d = mz <= zero ? zero : one / (((pi_axy * e) * e));
  // G = 1 / (1 + Λ(wo) + Λ(wi)).
  const F lambda_i = (Lambda)(g, x, y, z);
  const F mf = d * (one / ((1.0f + lambda_o) + lambda_i)) / ((4.0f * woz) * z);
  (F82TintTimes)(p, cos_h, mf, ok, rgb);
}

// GgxF82Lanes with 2 divisions instead of 9, from the unnormalised half
// vector h = wo + wi: with E = |h|²·e (e of D in the anisotropy axes) and
// S = cosθi·sqrt(1 + α²tan²θi) (so that Λ(wi) = (S/cosθi − 1)/2),
//   D·G/(4 cosθo cosθi) = |h|⁴ / (π αx αy E² · 4 cosθo ((1/2 + Λ(wo)) cosθi + S/2)),
// and cos θh = (wo·h)/|h| for the Fresnel term. Within 1e-6 (relative) of
// Eval (bsdf_test bounds it), not bit-identical: for the integrator's
// directional-light blocks only, where each image still depends only on its
// own light and the pixel, whatever the other lights or the thread count.
template <class F>
FF_ALWAYS_INLINE void GgxF82LanesFast(const GgxF82Lobe& p, F wox, F woy, F woz, F lambda_o, F x,
                                      F y, F z, F rgb[3]) {
  using I = MaskOf<F>;
  const F zero = Broadcast<F>(0.0f);
  const GgxDistribution& g = p.ggx;
  const float cr = g.cos_rotation, sr = g.sin_rotation;
  const F hx = wox + x, hy = woy + y, hz = woz + z;
  const F len2 = hx * hx + (hy * hy + hz * hz);
  const I ok = Gt(z, zero) & Gt(len2, Broadcast<F>(1e-14f)) & Gt(hz, zero);
  const F cos_h = (wox * hx + (woy * hy + woz * hz)) / Sqrt(len2);
  // E = |h|²·e, in the anisotropy axes.
  const F ax = (cr * hx + sr * hy) * (1.0f / g.alpha_x);
  const F ay = (-sr * hx + cr * hy) * (1.0f / g.alpha_y);
  const F e = (ax * ax + ay * ay) + hz * hz;
  // S = sqrt(cos²θi + (α-scaled sinθi)²).
  const F bx = (cr * x + sr * y) * g.alpha_x, by = (-sr * x + cr * y) * g.alpha_y;
  const F s = Sqrt(z * z + (bx * bx + by * by));
  const float pi_axy = kPi * g.alpha_x * g.alpha_y;
  const F denominator = ((pi_axy * e) * e) * ((4.0f * woz) * ((0.5f + lambda_o) * z + 0.5f * s));
  const F mf = ok ? (len2 * len2) / denominator : zero;
  (F82TintTimes)(p, cos_h, mf, ok, rgb);
}

// GgxF82LanesFast for an isotropic lobe (αx = αy = α) seen from one
// direction at every lane, from the cosines alone: with |h|² and the Fresnel
// factor of `view` (MakeIsoF82View, once per light), hz = cosθo + cosθi,
//   E = (|h|² − hz²)/α² + hz²,  S = sqrt(α² + (1 − α²) cos²θi),
// the same quantities as GgxF82LanesFast for unit wo and wi, rounded
// differently: |h|² − hz² cancels near the highlight, by ~1e-7/α² relative,
// so callers keep it to α ≥ 0.1 (there within 1e-4 relative of Eval where
// wo·wi > -0.9, 4.6e-5 the largest measured: bsdf_test).
template <class F>
FF_ALWAYS_INLINE void GgxF82LanesIso(const GgxF82Lobe& p, const IsoF82View& view, F woz, F lambda_o,
                                     F z, F rgb[3]) {
  using I = MaskOf<F>;
  const F zero = Broadcast<F>(0.0f);
  const float a = p.ggx.alpha_x, a2 = a * a;
  const F hz = woz + z;
  const I ok = view.len2 > 1e-14f ? Gt(z, zero) & Gt(hz, zero) : I{};
  const F hz2 = hz * hz;
  // |h|² − hz² = hx² + hy² ≥ 0 (rounding could take it below).
  const F hxy2 = view.len2 - hz2;
  const F e = (hxy2 < zero ? zero : hxy2) * (1.0f / a2) + hz2;
  const F s = Sqrt(a2 + (1.0f - a2) * (z * z));
  const float pi_axy = kPi * p.ggx.alpha_x * p.ggx.alpha_y;
  const F denominator = ((pi_axy * e) * e) * ((4.0f * woz) * ((0.5f + lambda_o) * z + 0.5f * s));
  const F mf = ok ? (view.len2 * view.len2) / denominator : zero;
  for (int ch = 0; ch < 3; ++ch) rgb[ch] = ok ? view.fresnel[ch] * mf : zero;
}
