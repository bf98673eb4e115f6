// The integrator's lane kernels, included three times by integrator_simd.cc: 8
// lanes built for baseline x86-64 (namespace simd8) and for AVX2
// (simd8_avx2), 16 lanes built for AVX-512 (simd16), each between
// FF_TARGET_BEGIN / FF_TARGET_END of its target; `L` names the matching lane
// functions of bsdf_lanes.h (lanes, lanes::avx2, lanes::v4: see
// bsdf_lanes.inc for why each target has its own copy).
// NOLINT(build/header_guard): included more than once on purpose.

// MakeShadingPoint, the view direction and Λ(wo) of `ggx` at the camera hits
// of lanes [o, o + lanes of F), lane-wise with the same operations in the
// same order (the same bits), into h (shaded: a hit with wo.z > 0). Lanes
// whose tangent is (nearly) parallel to the normal get fallback[i] = -1 and
// are left to the scalar code (Frame::FromXZ falls back to FromZ there).
template <class F>
FF_ALWAYS_INLINE void ShadeHitsLanes(const HitGather& g, int o, const GgxDistribution& ggx,
                                     HitLanes* h, int32_t* fallback) {
  using I = lanes::MaskOf<F>;
  const F zero = L::Broadcast<F>(0.0f);
  const F t = L::Load<F>(g.t + o), u = L::Load<F>(g.u + o), v = L::Load<F>(g.v + o);
  const F w0 = (1.0f - u) - v;
  F d[3], ng[3], ns[3], n[3];
  for (int a = 0; a < 3; ++a) {
    d[a] = L::Load<F>(g.direction[a] + o);
    L::Store(h->position[a] + o, L::Load<F>(g.origin[a] + o) + t * d[a]);
    ng[a] = L::Load<F>(g.geometric_normal[a] + o);
    n[a] = (w0 * L::Load<F>(g.normals[a] + o) + u * L::Load<F>(g.normals[3 + a] + o)) +
           v * L::Load<F>(g.normals[6 + a] + o);
  }
  // ns: the interpolated normal, normalised, where there is one of some length.
  const F n2 = n[0] * n[0] + (n[1] * n[1] + n[2] * n[2]);
  const I use_n = L::Load<I>(g.has_normals + o) & L::Gt(n2, L::Broadcast<F>(1e-12f));
  const F n_len = L::Sqrt(use_n ? n2 : L::Broadcast<F>(1.0f));
  for (int a = 0; a < 3; ++a) ns[a] = use_n ? n[a] / n_len : ng[a];
  // Parts are opaque: a back-face hit flips the frame.
  const I back = L::Gt(ng[0] * d[0] + (ng[1] * d[1] + ng[2] * d[2]), zero);
  for (int a = 0; a < 3; ++a) {
    ng[a] = back ? -ng[a] : ng[a];
    ns[a] = back ? -ns[a] : ns[a];
    L::Store(h->normal[a] + o, ng[a]);
  }
  // Frame::FromXZ(tangent, ns).
  F tan[3];
  for (int a = 0; a < 3; ++a) tan[a] = L::Load<F>(g.tangent[a] + o);
  const F n_dot_t = ns[0] * tan[0] + (ns[1] * tan[1] + ns[2] * tan[2]);
  F x[3];
  for (int a = 0; a < 3; ++a) x[a] = tan[a] - ns[a] * n_dot_t;
  const F x_len = L::Sqrt(x[0] * x[0] + (x[1] * x[1] + x[2] * x[2]));
  const I valid = L::Load<I>(g.valid + o);
  const I degenerate = valid & ~L::Gt(x_len, L::Broadcast<F>(1e-6f));
  const F safe_len = degenerate ? L::Broadcast<F>(1.0f) : x_len;
  for (int a = 0; a < 3; ++a) x[a] = x[a] / safe_len;
  const F y[3] = {ns[1] * x[2] - ns[2] * x[1], ns[2] * x[0] - ns[0] * x[2],
                  ns[0] * x[1] - ns[1] * x[0]};
  for (int a = 0; a < 3; ++a) {
    L::Store(h->frame[a] + o, x[a]);
    L::Store(h->frame[3 + a] + o, y[a]);
    L::Store(h->frame[6 + a] + o, ns[a]);
  }
  // wo = frame.ToLocal(-direction).
  const F e[3] = {-d[0], -d[1], -d[2]};
  const F wo[3] = {e[0] * x[0] + (e[1] * x[1] + e[2] * x[2]),
                   e[0] * y[0] + (e[1] * y[1] + e[2] * y[2]),
                   e[0] * ns[0] + (e[1] * ns[1] + e[2] * ns[2])};
  for (int a = 0; a < 3; ++a) L::Store(h->wo[a] + o, wo[a]);
  L::Store(h->lambda_o + o, L::Lambda(ggx, wo[0], wo[1], wo[2]));
  L::Store(h->shaded + o, valid & ~degenerate & L::Gt(wo[2], zero));
  L::Store(fallback + o, degenerate);
}

// Next-event estimation of directional light k (its fixed sample) at the
// lanes [o, o + lanes of F) of a block with an untextured F82 lobe,
// lane-wise: the operations of ShadeBlockLight, with the lobe's value from
// GgxF82LanesFast (within a few ulps of Bsdf::Eval) or GgxF82LanesIso, the
// shadow rays written into `packet` and the contributions into
// d->contrib[channel][lane] (0 where none is cast); d->lit[lane] is -1 where
// one is cast, and packet->valid too unless it surely escapes the scene
// (then it is lit without tracing).
template <class F>
FF_ALWAYS_INLINE void DirectionalF82Lanes(const RenderContext& c, size_t k, const HitLanes& h,
                                          int o, Packet* packet, DirectionalLanes* d) {
  using I = lanes::MaskOf<F>;
  const lanes::GgxF82Lobe& lobe = *c.f82;
  const LightSample& ls = *c.fixed_samples[k];
  const lanes::IsoF82View* iso = c.iso_views.empty() ? nullptr : &c.iso_views[k];
  const float offset = c.offset;
  const float* escape_lo = c.escape_lo;
  const float* escape_hi = c.escape_hi;
  const float lx = ls.wi.x(), ly = ls.wi.y(), lz = ls.wi.z();
  // Frame::ToLocal(ls.wi): each dot product as Eigen sums it, a0 + (a1 + a2).
  const auto axis = [&](int a) { return L::Load<F>(h.frame[a] + o); };
  const F wiz = lx * axis(6) + (ly * axis(7) + lz * axis(8));
  const F zero = L::Broadcast<F>(0.0f);
  // Below the horizon: no Bsdf value and no shadow ray.
  const I up = L::Load<I>(h.shaded + o) & L::Gt(wiz, zero);
  F f[3];
  if (iso != nullptr) {
    // Isotropic, one view direction: cosθi is all it takes of wi.
    L::GgxF82LanesIso(lobe, *iso, L::Load<F>(h.wo[2] + o), L::Load<F>(h.lambda_o + o), wiz, f);
  } else {
    const F wix = lx * axis(0) + (ly * axis(1) + lz * axis(2));
    const F wiy = lx * axis(3) + (ly * axis(4) + lz * axis(5));
    L::GgxF82LanesFast(lobe, L::Load<F>(h.wo[0] + o), L::Load<F>(h.wo[1] + o),
                       L::Load<F>(h.wo[2] + o), L::Load<F>(h.lambda_o + o), wix, wiy, wiz, f);
  }
  const I valid = up & ~(L::Le(f[0], zero) & L::Le(f[1], zero) & L::Le(f[2], zero));
  // f · (w · cosθi · Li / pdf), w = 1 for a delta light.
  // A directional light's pdf is 1, and x / 1 is x: no division then.
  const F w_cos = 1.0f * wiz;
  for (int ch = 0; ch < 3; ++ch) {
    const F li = w_cos * ls.radiance[ch];
    const F v = f[ch] * (ls.pdf == 1.0f ? li : li / ls.pdf);
    L::Store(d->contrib[ch] + o, valid ? v : zero);
  }
  // SpawnRay: off the surface along the geometric normal, to the side of wi.
  const F nx = L::Load<F>(h.normal[0] + o), ny = L::Load<F>(h.normal[1] + o),
          nz = L::Load<F>(h.normal[2] + o);
  const F n_dot_l = nx * lx + (ny * ly + nz * lz);
  const F shift = (n_dot_l >= zero ? L::Broadcast<F>(1.0f) : L::Broadcast<F>(-1.0f)) * offset;
  const F org[3] = {L::Load<F>(h.position[0] + o) + shift * nx,
                    L::Load<F>(h.position[1] + o) + shift * ny,
                    L::Load<F>(h.position[2] + o) + shift * nz};
  L::Store(packet->org_x + o, org[0]);
  L::Store(packet->org_y + o, org[1]);
  L::Store(packet->org_z + o, org[2]);
  // Rays that leave the scene's bounds (RenderContext::escape_lo/hi) are lit
  // without tracing; the others end where they leave them (Escapes).
  const float l[3] = {lx, ly, lz};
  I escapes = I{};
  F t_exit =
      L::Broadcast<F>(std::isfinite(ls.distance) ? std::max(0.0f, ls.distance - 2.0f * offset)
                                                 : std::numeric_limits<float>::infinity());
  for (int a = 0; a < 3; ++a) {
    if (l[a] >= 0.0f) escapes |= L::Gt(org[a], L::Broadcast<F>(escape_hi[a]));
    if (l[a] <= 0.0f) escapes |= L::Lt(org[a], L::Broadcast<F>(escape_lo[a]));
    if (l[a] != 0.0f) {
      const F t = ((l[a] > 0.0f ? escape_hi[a] : escape_lo[a]) - org[a]) * (1.0f / l[a]);
      t_exit = t < t_exit ? t : t_exit;
    }
  }
  L::Store(packet->dir_x + o, L::Broadcast<F>(lx));
  L::Store(packet->dir_y + o, L::Broadcast<F>(ly));
  L::Store(packet->dir_z + o, L::Broadcast<F>(lz));
  L::Store(packet->t_near + o, zero);
  L::Store(packet->t_far + o, t_exit);
  L::Store(packet->valid + o, valid & ~escapes);
  L::Store(d->lit + o, valid);
}
