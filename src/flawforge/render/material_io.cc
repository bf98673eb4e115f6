#include "flawforge/render/material_io.h"

#include <cstdio>
#include <filesystem>
#include <sstream>

#include "flawforge/recipe/dict.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::render {
namespace {

namespace fs = std::filesystem;

// Shortest text that reads back as the same float.
std::string Num(float v) {
  char buf[32];
  for (int digits = 6; digits <= 9; ++digits) {
    std::snprintf(buf, sizeof(buf), "%.*g", digits, static_cast<double>(v));
    if (std::strtof(buf, nullptr) == v) break;
  }
  return buf;
}

std::string Num(const Rgb& c) {
  return "[" + Num(c[0]) + ", " + Num(c[1]) + ", " + Num(c[2]) + "]";
}

// A YAML double-quoted scalar (paths may hold ':' or '#').
std::string Quoted(const std::string& s) {
  std::string out = "\"";
  for (char c : s) {
    if (c == '"' || c == '\\') out += '\\';
    out += c;
  }
  return out + "\"";
}

class Section {
 public:
  explicit Section(std::ostringstream& out, int indent) : out_(out), indent_(indent, ' ') {}
  void Key(const std::string& key, const std::string& value) {
    out_ << indent_ << key << ": " << value << "\n";
  }
  void Key(const std::string& key, float value) { Key(key, Num(value)); }
  void Key(const std::string& key, const Rgb& value) { Key(key, Num(value)); }

 private:
  std::ostringstream& out_;
  std::string indent_;
};

bool HasAnyMap(const TextureOptions& t) {
  return !t.base_color.empty() || !t.roughness.empty() || !t.metallic.empty() || !t.normal.empty();
}

void WriteTextures(std::ostringstream& out, const TextureOptions& t) {
  out << "  textures:\n";
  Section s(out, 4);
  if (!t.base_color.empty()) s.Key("base_color", Quoted(t.base_color));
  if (!t.roughness.empty()) s.Key("roughness", Quoted(t.roughness));
  if (!t.metallic.empty()) s.Key("metallic", Quoted(t.metallic));
  if (!t.normal.empty()) {
    s.Key("normal", Quoted(t.normal));
    s.Key("normal_convention",
          t.normal_convention == NormalMapConvention::kDirectX ? "directx" : "opengl");
    s.Key("normal_strength", t.normal_strength);
  }
  if (t.mapping == TextureMapping::kUv) {
    s.Key("mapping", "uv");
    s.Key("uv_scale", t.uv_scale);
  } else {
    s.Key("mapping", "triplanar");
    s.Key("scale_mm", t.scale_mm);
    s.Key("triplanar_sharpness", t.triplanar_sharpness);
  }
}

// `p` relative to `dir` when it names an existing place or is absolute; as
// given otherwise.
std::string RelativeTo(const std::string& p, const fs::path& dir) {
  if (p.empty()) return p;
  std::error_code ec;
  const fs::path abs = fs::absolute(p, ec);
  if (ec) return p;
  const fs::path base = fs::absolute(dir.empty() ? fs::path(".") : dir, ec);
  if (ec) return p;
  const fs::path rel = abs.lexically_normal().lexically_relative(base.lexically_normal());
  return rel.empty() ? p : rel.generic_string();
}

// Whether `material` is `{file: PATH}`, an include. A `type: measured` with
// an old `file:` (now `table:`) is left to ParseMaterial, which says so.
bool IsInclude(const recipe::Dict& material) {
  if (!material.Has("file")) return false;
  return !(material.Contains("type") && material.GetString("type", "") == "measured");
}

}  // namespace

MaterialFile ParseMaterialSection(const recipe::Dict& material) {
  MaterialFile out;
  if (IsInclude(material)) {
    for (const std::string& key : material.Keys()) {
      if (key != "file") {
        material.Fail(key, "'" + key + "' beside 'file' in a material section",
                      "put every material key in the material file, or drop 'file'");
      }
    }
    std::string path = material.GetString("file", "");
    if (path.empty()) material.Fail("file", "'file' is empty", "name a material file");
    const fs::path dir = fs::path(material.file()).parent_path();
    if (!fs::path(path).is_absolute() && !dir.empty()) path = (dir / path).lexically_normal();
    try {
      return LoadMaterialFile(path);
    } catch (const Error& e) {
      throw Error(e.what_text(), material.LocationOf("file") + " (" + e.where() + ")", e.fix());
    }
  }
  out.material = ParseMaterial(material);
  if (material.Has("textures")) out.textures = ParseTextureOptions(material.Child("textures"));
  return out;
}

MaterialFile LoadMaterialFile(const std::string& path) {
  std::error_code ec;
  if (!fs::is_regular_file(path, ec)) {
    throw Error("material file not found", path,
                "give the path of a material file (YAML with a 'material:' section)");
  }
  const recipe::Dict root = recipe::Dict::Load(path);
  const int64_t version = root.GetInt("version", 1);
  if (version != 1) {
    root.Fail("version", "material file version " + std::to_string(version) + " is not known",
              "use version: 1");
  }
  if (!root.Has("material")) {
    root.Fail("material", "the file has no 'material:' section",
              "write the material's keys under 'material:'");
  }
  const recipe::Dict material = root.Child("material");
  if (IsInclude(material)) {
    material.Fail("file", "a material file may not include another",
                  "copy the included material's keys here");
  }
  MaterialFile out = ParseMaterialSection(material);
  root.ReportUnused();
  return out;
}

std::string MaterialFileYaml(const Material& m, const TextureOptions& textures,
                             const std::string& comment) {
  std::ostringstream out;
  if (!comment.empty()) {
    std::istringstream lines(comment);
    std::string line;
    while (std::getline(lines, line)) out << "# " << line << "\n";
  }
  out << "version: 1\nmaterial:\n";
  Section s(out, 2);
  switch (m.type) {
    case MaterialType::kLambert:
      s.Key("type", "lambert");
      s.Key("albedo", m.base_color);
      break;
    case MaterialType::kConductor:
      s.Key("type", "conductor");
      s.Key("roughness", m.roughness);
      s.Key("anisotropic", m.anisotropic);
      s.Key("anisotropic_rotation", m.anisotropic_rotation);
      if (m.conductor_use_ior) {
        s.Key("eta", m.conductor_eta);
        s.Key("k", m.conductor_k);
      } else {
        s.Key("f0", m.conductor_f0);
        s.Key("f82", m.specular_tint);
      }
      break;
    case MaterialType::kPrincipled:
      s.Key("type", "principled");
      s.Key("base_color", m.base_color);
      s.Key("metallic", m.metallic);
      s.Key("roughness", m.roughness);
      s.Key("ior", m.ior);
      s.Key("specular_ior_level", m.specular_ior_level);
      s.Key("specular_tint", m.specular_tint);
      s.Key("anisotropic", m.anisotropic);
      s.Key("anisotropic_rotation", m.anisotropic_rotation);
      s.Key("coat_weight", m.coat_weight);
      s.Key("coat_roughness", m.coat_roughness);
      s.Key("coat_ior", m.coat_ior);
      s.Key("coat_tint", m.coat_tint);
      break;
    case MaterialType::kWard:
      s.Key("type", "ward");
      s.Key("kd", m.base_color);
      s.Key("ks", m.ward_ks);
      s.Key("alpha_x", m.ward_alpha_x);
      s.Key("alpha_y", m.ward_alpha_y);
      break;
    case MaterialType::kLafortune:
      s.Key("type", "lafortune");
      s.Key("kd", m.base_color);
      out << "  lobes:\n";
      for (int j = 0; j < m.lafortune_num_lobes && j < kMaxLafortuneLobes; ++j) {
        const LafortuneLobe& l = m.lafortune_lobes[j];
        out << "    - {cx: " << Num(l.cx) << ", cy: " << Num(l.cy) << ", cz: " << Num(l.cz)
            << ", n: " << Num(l.n) << ", rho: " << Num(l.rho) << "}\n";
      }
      break;
    case MaterialType::kMeasured:
      s.Key("type", "measured");
      s.Key("table", Quoted(m.measured_file));
      s.Key("tint", m.measured_tint);
      break;
  }
  if (HasAnyMap(textures)) WriteTextures(out, textures);
  return out.str();
}

void WriteMaterialFile(const std::string& path, const Material& material,
                       const TextureOptions& textures, const std::string& comment) {
  const fs::path dir = fs::path(path).parent_path();
  TextureOptions t = textures;
  for (std::string* p : {&t.base_color, &t.roughness, &t.metallic, &t.normal}) {
    *p = RelativeTo(*p, dir);
  }
  Material m = material;
  m.measured_file = RelativeTo(m.measured_file, dir);
  WriteFileAtomic(path, MaterialFileYaml(m, t, comment));
}

}  // namespace flawforge::render
