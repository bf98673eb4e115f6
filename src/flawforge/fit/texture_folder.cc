#include "flawforge/fit/texture_folder.h"

#include <algorithm>
#include <cctype>
#include <filesystem>
#include <map>

#include "flawforge/render/material_io.h"
#include "flawforge/util/error.h"
#include "flawforge/util/log.h"
#include "flawforge/util/strings.h"

namespace flawforge::fit {
namespace {

namespace fs = std::filesystem;

enum class MapKind { kNone, kBaseColor, kRoughness, kMetallic, kNormal, kUnused };

// One file's reading of its name.
struct Classified {
  MapKind kind = MapKind::kNone;
  // Normal maps: "gl", "dx" or empty (the name does not say).
  std::string convention;
  // The word that decided.
  std::string word;
};

std::vector<std::string> Words(const std::string& stem) {
  std::vector<std::string> words;
  std::string cur;
  for (char c : stem) {
    if (c == '_' || c == '-' || c == '.' || c == ' ') {
      if (!cur.empty()) words.push_back(cur);
      cur.clear();
    } else {
      cur += static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
    }
  }
  if (!cur.empty()) words.push_back(cur);
  return words;
}

MapKind KindOfWord(const std::string& w) {
  static const std::map<std::string, MapKind> kWords = {
      {"color", MapKind::kBaseColor},
      {"colour", MapKind::kBaseColor},
      {"albedo", MapKind::kBaseColor},
      {"basecolor", MapKind::kBaseColor},
      {"basecolour", MapKind::kBaseColor},
      {"diffuse", MapKind::kBaseColor},
      {"diff", MapKind::kBaseColor},
      {"col", MapKind::kBaseColor},
      {"roughness", MapKind::kRoughness},
      {"rough", MapKind::kRoughness},
      {"metalness", MapKind::kMetallic},
      {"metallic", MapKind::kMetallic},
      {"metal", MapKind::kMetallic},
      {"normal", MapKind::kNormal},
      {"nor", MapKind::kNormal},
      {"nrm", MapKind::kNormal},
      {"normalgl", MapKind::kNormal},
      {"normaldx", MapKind::kNormal},
      {"displacement", MapKind::kUnused},
      {"disp", MapKind::kUnused},
      {"height", MapKind::kUnused},
      {"bump", MapKind::kUnused},
      {"ao", MapKind::kUnused},
      {"ambientocclusion", MapKind::kUnused},
      {"occlusion", MapKind::kUnused},
      {"arm", MapKind::kUnused},
      {"orm", MapKind::kUnused},
      {"opacity", MapKind::kUnused},
      {"emission", MapKind::kUnused},
      {"specular", MapKind::kUnused},
      {"spec", MapKind::kUnused},
      {"gloss", MapKind::kUnused},
      {"glossiness", MapKind::kUnused},
  };
  const auto it = kWords.find(w);
  return it == kWords.end() ? MapKind::kNone : it->second;
}

Classified Classify(const std::string& stem) {
  const std::vector<std::string> words = Words(stem);
  // "base_color" / "base colour" are two words.
  for (size_t i = words.size(); i-- > 0;) {
    std::string w = words[i];
    if ((w == "color" || w == "colour") && i > 0 && words[i - 1] == "base") w = "basecolor";
    const MapKind kind = KindOfWord(w);
    if (kind == MapKind::kNone) continue;
    Classified c;
    c.kind = kind;
    c.word = words[i];
    if (kind == MapKind::kNormal) {
      if (w == "normalgl") c.convention = "gl";
      if (w == "normaldx") c.convention = "dx";
      if (i + 1 < words.size() && (words[i + 1] == "gl" || words[i + 1] == "dx")) {
        c.convention = words[i + 1];
      }
    }
    return c;
  }
  return {};
}

bool IsImage(const fs::path& p) {
  std::string ext = p.extension().string();
  for (char& c : ext) c = static_cast<char>(std::tolower(static_cast<unsigned char>(c)));
  return ext == ".png" || ext == ".jpg" || ext == ".jpeg" || ext == ".exr" || ext == ".tif" ||
         ext == ".tiff";
}

const char* KindName(MapKind k) {
  switch (k) {
    case MapKind::kBaseColor:
      return "base_color";
    case MapKind::kRoughness:
      return "roughness";
    case MapKind::kMetallic:
      return "metallic";
    case MapKind::kNormal:
      return "normal";
    default:
      return "unused";
  }
}

}  // namespace

void TextureMaterialOptions::Check() const {
  FF_CHECK_OPTION(!folder.empty(), "folder", "give the folder that holds the texture maps");
  FF_CHECK_OPTION(type == "principled" || type == "conductor" || type == "lambert", "type",
                  "use principled, conductor or lambert");
  FF_CHECK_OPTION(mapping == "uv" || mapping == "triplanar", "mapping", "use uv or triplanar");
  FF_CHECK_OPTION(std::isfinite(scale_mm) && scale_mm > 0.0f, "scale-mm",
                  "give the size of one texture tile on the part in mm (> 0)");
  FF_CHECK_OPTION(std::isfinite(uv_scale) && uv_scale > 0.0f, "uv-scale",
                  "give the repeats per UV unit (> 0)");
  FF_CHECK_OPTION(
      normal_convention.empty() || normal_convention == "opengl" || normal_convention == "directx",
      "normal-convention", "use opengl or directx");
}

render::Material TextureMaterialBase(const TextureMaterialOptions& options) {
  render::Material m;
  if (options.type == "lambert") m.type = render::MaterialType::kLambert;
  if (options.type == "conductor") m.type = render::MaterialType::kConductor;
  if (options.type == "principled") m.type = render::MaterialType::kPrincipled;
  return m;
}

TextureFolder FindTextureFolder(const TextureMaterialOptions& options) {
  options.Check();
  const fs::path dir(options.folder);
  std::error_code ec;
  if (!fs::is_directory(dir, ec)) {
    throw Error("the texture folder does not exist or is not a folder", dir.string(),
                "give the folder that holds the maps (e.g. *_Color.jpg, *_Roughness.jpg)");
  }
  std::vector<fs::path> files;
  for (const auto& e : fs::directory_iterator(dir, ec)) {
    if (e.is_regular_file() && IsImage(e.path())) files.push_back(e.path());
  }
  // Directory order is not portable; sorted names make errors and warnings stable.
  std::sort(files.begin(), files.end());

  TextureFolder out;
  std::map<MapKind, std::vector<std::pair<fs::path, Classified>>> found;
  for (const fs::path& f : files) {
    const Classified c = Classify(f.stem().string());
    const std::string name = f.filename().string();
    if (c.kind == MapKind::kNone) {
      out.warnings.push_back(name + ": not used (its name names no map; a preview image?)");
    } else if (c.kind == MapKind::kUnused) {
      out.warnings.push_back(name + ": not used ('" + c.word +
                             "' maps are not supported by the renderer)");
    } else {
      found[c.kind].push_back({f, c});
    }
  }
  if (found.empty()) {
    throw Error("no texture map found in the folder", dir.string(),
                "name the maps by their role, e.g. Name_Color.jpg, Name_Roughness.jpg, "
                "Name_Metalness.jpg, Name_NormalGL.png (ambientCG), name_diff_1k.jpg "
                "(Poly Haven) or albedo.png, roughness.png, metallic.png, normal.png");
  }
  // ambientCG ships both conventions of the normal map: keep the one the
  // option asks for (default OpenGL, the renderer's own), drop the other.
  if (auto it = found.find(MapKind::kNormal); it != found.end() && it->second.size() > 1) {
    const std::string want = options.normal_convention == "directx" ? "dx" : "gl";
    auto& v = it->second;
    const bool has_gl =
        std::any_of(v.begin(), v.end(), [](const auto& p) { return p.second.convention == "gl"; });
    const bool has_dx =
        std::any_of(v.begin(), v.end(), [](const auto& p) { return p.second.convention == "dx"; });
    if (has_gl && has_dx) {
      std::vector<std::pair<fs::path, Classified>> keep;
      for (auto& p : v) {
        if (p.second.convention == want) {
          keep.push_back(p);
        } else {
          out.warnings.push_back(p.first.filename().string() + ": not used (the " +
                                 (want == "gl" ? "OpenGL" : "DirectX") +
                                 " normal map of the set is used instead)");
        }
      }
      v = keep;
    }
  }
  for (const auto& [kind, v] : found) {
    if (v.size() < 2) continue;
    std::string names;
    for (const auto& p : v) names += (names.empty() ? "" : ", ") + p.first.filename().string();
    throw Error(std::string("two or more files could be the ") + KindName(kind) + " map: " + names,
                dir.string(),
                "keep one of them in the folder (move the others, e.g. other resolutions or "
                "formats, to another folder)");
  }

  render::TextureOptions& t = out.textures;
  const auto path_of = [&](MapKind k) -> std::string {
    const auto it = found.find(k);
    return it == found.end() ? std::string() : it->second.front().first.string();
  };
  t.base_color = path_of(MapKind::kBaseColor);
  t.roughness = path_of(MapKind::kRoughness);
  t.metallic = path_of(MapKind::kMetallic);
  t.normal = path_of(MapKind::kNormal);
  if (!t.normal.empty()) {
    const Classified& c = found[MapKind::kNormal].front().second;
    std::string conv;
    if (!c.convention.empty()) {
      conv = c.convention == "dx" ? "directx" : "opengl";
      out.normal_convention_source = "name";
      if (!options.normal_convention.empty() && options.normal_convention != conv) {
        throw Error("the normal map's name says " + conv + " but --normal-convention says " +
                        options.normal_convention,
                    t.normal, "leave out --normal-convention, or rename the file");
      }
    } else if (!options.normal_convention.empty()) {
      conv = options.normal_convention;
      out.normal_convention_source = "option";
    } else {
      conv = "opengl";
      out.normal_convention_source = "assumed";
      out.notes.push_back(fs::path(t.normal).filename().string() +
                          ": the name does not say OpenGL or DirectX; OpenGL (+y up, as "
                          "Blender and ambientCG's _GL) is assumed. If bumps look inverted "
                          "along y, pass --normal-convention directx");
    }
    t.normal_convention = conv == "directx" ? render::NormalMapConvention::kDirectX
                                            : render::NormalMapConvention::kOpenGl;
  }
  const render::Material base = TextureMaterialBase(options);
  const auto unused_by_type = [&](std::string* path, const char* what) {
    if (path->empty()) return;
    out.warnings.push_back(fs::path(*path).filename().string() + ": not used (a " + options.type +
                           " material has no " + what + ")");
    path->clear();
  };
  if (base.type == render::MaterialType::kLambert) {
    unused_by_type(&t.roughness, "roughness");
    unused_by_type(&t.metallic, "metallic");
  } else if (base.type == render::MaterialType::kConductor) {
    unused_by_type(&t.metallic, "metallic (it is all metal)");
  }
  t.mapping = options.mapping == "triplanar" ? render::TextureMapping::kTriplanar
                                             : render::TextureMapping::kUv;
  t.scale_mm = options.scale_mm;
  t.uv_scale = options.uv_scale;
  t.Check();
  // Loads every map once: a packed or unreadable map is an error now, not at render time.
  (void)render::TextureSet::Load(t);
  return out;
}

TextureFolder WriteTextureMaterial(const TextureMaterialOptions& options,
                                   const std::string& output_path) {
  TextureFolder found = FindTextureFolder(options);
  for (const std::string& w : found.warnings) FF_LOG(Warning) << w;
  for (const std::string& n : found.notes) FF_LOG(Info) << n;
  std::string comment = "written by flawforge texture-material from " + options.folder;
  for (const std::string& n : found.notes) comment += "\n" + n;
  render::WriteMaterialFile(output_path, TextureMaterialBase(options), found.textures, comment);
  return found;
}

}  // namespace flawforge::fit
