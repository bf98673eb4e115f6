// The Material of bsdf.h: its checks, its fittable parameters, the recipe
// parser (`material:`) and MakeBsdf, which turns it into a Bsdf per point.
#include <algorithm>
#include <string>
#include <vector>

#include "flawforge/recipe/dict.h"
#include "flawforge/render/analytic_bsdfs.h"
#include "flawforge/render/bsdf.h"
#include "flawforge/render/measured_brdf.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

namespace {

using internal::GetFloat;
using internal::GetRgb;
using internal::InUnit;

struct MetalPreset {
  const char* name;
  Rgb eta, k;
};

// Complex IOR at about 650, 550, 450 nm (linear-RGB primaries), from
// published optical constants (Palik, Rakić).
const MetalPreset* FindMetal(const std::string& name) {
  static const MetalPreset kMetals[] = {
      {"gold", Rgb(0.143f, 0.374f, 1.442f), Rgb(3.983f, 2.385f, 1.603f)},
      {"silver", Rgb(0.155f, 0.117f, 0.138f), Rgb(4.828f, 3.122f, 2.147f)},
      {"copper", Rgb(0.200f, 0.924f, 1.102f), Rgb(3.912f, 2.452f, 2.142f)},
      {"aluminium", Rgb(1.657f, 0.880f, 0.521f), Rgb(9.224f, 6.270f, 4.837f)},
  };
  for (const MetalPreset& m : kMetals) {
    if (name == m.name) return &m;
  }
  return nullptr;
}

// A measured material shades only with its table; one built in code without
// MeasuredBrdf::Load would otherwise dereference null at the first Eval.
void CheckMeasuredTable(const Material& m) {
  if (m.type != MaterialType::kMeasured || m.measured != nullptr) return;
  throw Error("a measured material has no BRDF table",
              m.measured_file.empty() ? "material 'table'" : m.measured_file,
              "give 'table: FILE' (.binary or .csv) in the material, or set Material::measured "
              "from MeasuredBrdf::Load in code")
      .WithField("table");
}

}  // namespace

void Material::Check() const {
  const std::string fix01 = "use a value in [0, 1]";
  const bool has_kd = type == MaterialType::kWard || type == MaterialType::kLafortune;
  FF_CHECK_OPTION(InUnit(base_color),
                  type == MaterialType::kLambert ? "albedo" : (has_kd ? "kd" : "base_color"),
                  "use linear RGB values in [0, 1]");
  FF_CHECK_OPTION(metallic >= 0 && metallic <= 1, "metallic", fix01);
  FF_CHECK_OPTION(roughness >= 0 && roughness <= 1, "roughness", fix01);
  FF_CHECK_OPTION(anisotropic >= 0 && anisotropic <= 1, "anisotropic", fix01);
  FF_CHECK_OPTION(anisotropic_rotation >= 0 && anisotropic_rotation <= 1, "anisotropic_rotation",
                  "give the rotation in turns, [0, 1]");
  FF_CHECK_OPTION((conductor_eta > 0.0f).all(), "eta", "use positive values");
  FF_CHECK_OPTION((conductor_k >= 0.0f).all(), "k", "use values ≥ 0");
  FF_CHECK_OPTION(InUnit(conductor_f0), "f0", "use linear RGB values in [0, 1]");
  FF_CHECK_OPTION(ior >= 1 && ior <= 10, "ior", "use an IOR in [1, 10], e.g. 1.5");
  FF_CHECK_OPTION(specular_ior_level >= 0 && specular_ior_level <= 1, "specular_ior_level",
                  "use [0, 1]; 0.5 keeps the IOR's reflectance");
  FF_CHECK_OPTION(InUnit(specular_tint), "specular_tint", "use linear RGB values in [0, 1]");
  FF_CHECK_OPTION(coat_weight >= 0 && coat_weight <= 1, "coat_weight", fix01);
  FF_CHECK_OPTION(coat_roughness >= 0 && coat_roughness <= 1, "coat_roughness", fix01);
  FF_CHECK_OPTION(coat_ior >= 1 && coat_ior <= 10, "coat_ior", "use an IOR in [1, 10], e.g. 1.5");
  FF_CHECK_OPTION(InUnit(coat_tint), "coat_tint", "use linear RGB values in [0, 1]");
  internal::CheckAnalyticMaterial(*this);
  FF_CHECK_OPTION((measured_tint >= 0.0f).all() && (measured_tint <= 2.0f).all(), "tint",
                  "use linear RGB factors in [0, 2]");
  CheckMeasuredTable(*this);
}

std::vector<MaterialParam> Material::Params() {
  std::vector<MaterialParam> p;
  switch (type) {
    case MaterialType::kLambert:
      p.push_back({"albedo", base_color.data(), 3, 0.0f, 1.0f});
      break;
    case MaterialType::kConductor:
      p.push_back({"roughness", &roughness, 1, 0.0f, 1.0f});
      p.push_back({"anisotropic", &anisotropic, 1, 0.0f, 1.0f});
      p.push_back({"anisotropic_rotation", &anisotropic_rotation, 1, 0.0f, 1.0f});
      if (conductor_use_ior) {
        p.push_back({"eta", conductor_eta.data(), 3, 0.01f, 10.0f});
        p.push_back({"k", conductor_k.data(), 3, 0.0f, 20.0f});
      } else {
        p.push_back({"f0", conductor_f0.data(), 3, 0.0f, 1.0f});
        p.push_back({"f82", specular_tint.data(), 3, 0.0f, 1.0f});
      }
      break;
    case MaterialType::kPrincipled:
      p.push_back({"base_color", base_color.data(), 3, 0.0f, 1.0f});
      p.push_back({"metallic", &metallic, 1, 0.0f, 1.0f});
      p.push_back({"roughness", &roughness, 1, 0.0f, 1.0f});
      p.push_back({"ior", &ior, 1, 1.0f, 10.0f});
      p.push_back({"specular_ior_level", &specular_ior_level, 1, 0.0f, 1.0f});
      p.push_back({"specular_tint", specular_tint.data(), 3, 0.0f, 1.0f});
      p.push_back({"anisotropic", &anisotropic, 1, 0.0f, 1.0f});
      p.push_back({"anisotropic_rotation", &anisotropic_rotation, 1, 0.0f, 1.0f});
      p.push_back({"coat_weight", &coat_weight, 1, 0.0f, 1.0f});
      p.push_back({"coat_roughness", &coat_roughness, 1, 0.0f, 1.0f});
      p.push_back({"coat_ior", &coat_ior, 1, 1.0f, 10.0f});
      p.push_back({"coat_tint", coat_tint.data(), 3, 0.0f, 1.0f});
      break;
    case MaterialType::kWard:
    case MaterialType::kLafortune:
      internal::AppendAnalyticParams(this, &p);
      break;
    case MaterialType::kMeasured:
      p.push_back({"tint", measured_tint.data(), 3, 0.0f, 2.0f});
      break;
  }
  return p;
}

Material ParseMaterial(const recipe::Dict& dict) {
  Material m;
  const std::string type =
      dict.GetEnum("type", "principled",
                   {"lambert", "conductor", "principled", "ward", "lafortune", "measured"});
  if (type == "ward") {
    m.type = MaterialType::kWard;
    internal::ParseWardKeys(dict, &m);
  } else if (type == "lafortune") {
    m.type = MaterialType::kLafortune;
    internal::ParseLafortuneKeys(dict, &m);
  } else if (type == "measured") {
    m.type = MaterialType::kMeasured;
    internal::ParseMeasuredKeys(dict, &m);
  } else if (type == "lambert") {
    m.type = MaterialType::kLambert;
    m.base_color = GetRgb(dict, "albedo", m.base_color);
  } else if (type == "conductor") {
    m.type = MaterialType::kConductor;
    m.roughness = GetFloat(dict, "roughness", m.roughness);
    m.anisotropic = GetFloat(dict, "anisotropic", m.anisotropic);
    m.anisotropic_rotation = GetFloat(dict, "anisotropic_rotation", m.anisotropic_rotation);
    const bool has_metal = dict.Has("metal");
    const bool has_ior = dict.Has("eta") || dict.Has("k");
    const bool has_f0 = dict.Has("f0") || dict.Has("f82");
    if (static_cast<int>(has_metal) + static_cast<int>(has_ior) + static_cast<int>(has_f0) > 1) {
      dict.Fail(has_metal ? "metal" : "eta", "give only one of metal, eta/k or f0/f82",
                "remove the others");
    }
    if (has_metal) {
      const std::string name =
          dict.GetEnum("metal", "aluminium", {"gold", "silver", "copper", "aluminium"});
      const MetalPreset* preset = FindMetal(name);
      m.conductor_use_ior = true;
      m.conductor_eta = preset->eta;
      m.conductor_k = preset->k;
    } else if (has_ior) {
      m.conductor_use_ior = true;
      m.conductor_eta = GetRgb(dict, "eta", m.conductor_eta);
      m.conductor_k = GetRgb(dict, "k", m.conductor_k);
    } else {
      m.conductor_f0 = GetRgb(dict, "f0", m.conductor_f0);
      m.specular_tint = GetRgb(dict, "f82", m.specular_tint);
    }
  } else {
    m.type = MaterialType::kPrincipled;
    m.base_color = GetRgb(dict, "base_color", m.base_color);
    m.metallic = GetFloat(dict, "metallic", m.metallic);
    m.roughness = GetFloat(dict, "roughness", m.roughness);
    m.ior = GetFloat(dict, "ior", m.ior);
    m.specular_ior_level = GetFloat(dict, "specular_ior_level", m.specular_ior_level);
    m.specular_tint = GetRgb(dict, "specular_tint", m.specular_tint);
    m.anisotropic = GetFloat(dict, "anisotropic", m.anisotropic);
    m.anisotropic_rotation = GetFloat(dict, "anisotropic_rotation", m.anisotropic_rotation);
    m.coat_weight = GetFloat(dict, "coat_weight", m.coat_weight);
    m.coat_roughness = GetFloat(dict, "coat_roughness", m.coat_roughness);
    m.coat_ior = GetFloat(dict, "coat_ior", m.coat_ior);
    m.coat_tint = GetRgb(dict, "coat_tint", m.coat_tint);
  }
  dict.Checked([&] { m.Check(); });
  return m;
}

Bsdf MakeBsdf(const Material& material, const ShadingOverrides* overrides) {
  Rgb base_color = material.base_color;
  float roughness = material.roughness;
  float metallic = material.metallic;
  if (overrides != nullptr) {
    if (overrides->has_base_color) base_color = overrides->base_color.cwiseMax(0).cwiseMin(1);
    if (overrides->has_roughness) roughness = std::clamp(overrides->roughness, 0.0f, 1.0f);
    if (overrides->has_metallic) metallic = std::clamp(overrides->metallic, 0.0f, 1.0f);
  }
  switch (material.type) {
    case MaterialType::kLambert:
      return Bsdf(LambertBsdf{base_color});
    case MaterialType::kConductor: {
      ConductorBsdf c;
      c.ggx = GgxFromRoughness(roughness, material.anisotropic);
      c.ggx.SetRotation(material.anisotropic_rotation);
      if (material.conductor_use_ior) {
        c.fresnel = ConductorBsdf::FresnelModel::kComplexIor;
        c.eta = material.conductor_eta;
        c.k = material.conductor_k;
      } else {
        c.fresnel = ConductorBsdf::FresnelModel::kF82Tint;
        // An albedo texture on a conductor is its F0 map.
        c.f0 =
            overrides != nullptr && overrides->has_base_color ? base_color : material.conductor_f0;
        c.f82 = material.specular_tint;
      }
      return Bsdf(c);
    }
    case MaterialType::kPrincipled: {
      PrincipledBsdf p;
      p.base_color = base_color;
      p.metallic = metallic;
      p.ggx = GgxFromRoughness(roughness, material.anisotropic);
      p.ggx.SetRotation(material.anisotropic_rotation);
      // Blender 4.x: IOR level 0.5 keeps the IOR; otherwise F0 scales by
      // 2·level and the IOR follows from the new F0.
      float eta = material.ior;
      if (material.specular_ior_level != 0.5f) {
        const float f0 =
            std::min(F0FromIor(material.ior) * 2.0f * material.specular_ior_level, 0.81f);
        eta = IorFromF0(f0);
      }
      p.specular_eta = eta;
      p.specular_tint = material.specular_tint;
      p.coat_weight = material.coat_weight;
      const float coat_alpha = Sqr(material.coat_roughness);
      p.coat_ggx = GgxDistribution(coat_alpha, coat_alpha);
      p.coat_eta = material.coat_ior;
      p.coat_tint = material.coat_tint;
      return Bsdf(p);
    }
    case MaterialType::kWard:
    case MaterialType::kLafortune:
      return internal::MakeAnalyticBsdf(material, base_color);
    case MaterialType::kMeasured: {
      CheckMeasuredTable(material);
      // A base-colour map multiplies the tint.
      Rgb tint = material.measured_tint;
      if (overrides != nullptr && overrides->has_base_color) tint *= base_color;
      return Bsdf(MeasuredBsdf{material.measured.get(), tint});
    }
  }
  return Bsdf();
}

}  // namespace flawforge::render
