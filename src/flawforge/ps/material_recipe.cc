// The materials of the material solver, read from a recipe section or a file.
#include <filesystem>
#include <string>

#include "flawforge/ps/material_solver.h"
#include "flawforge/recipe/dict.h"
#include "flawforge/util/error.h"

namespace flawforge::ps {
namespace {

// The constant material of `file`; an error at `where` if it has texture maps.
render::Material ConstantMaterial(const render::MaterialFile& file, const std::string& where) {
  const render::TextureOptions& t = file.textures;
  if (!t.base_color.empty() || !t.roughness.empty() || !t.metallic.empty() || !t.normal.empty()) {
    throw Error("the material solver models a constant material; texture maps are not used", where,
                "remove 'textures:' from the material given to the solver");
  }
  return file.material;
}

}  // namespace

render::Material ParsePsMaterial(const recipe::Dict& section) {
  if (section.Has("textures")) {
    section.Fail("textures",
                 "the material solver models a constant material; texture maps are not used",
                 "remove 'textures:' from the material given to the solver");
  }
  const render::MaterialFile file = render::ParseMaterialSection(section);
  section.ReportUnused();
  return ConstantMaterial(file, section.LocationOf("file"));
}

render::Material LoadPsMaterial(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    throw Error("the material file does not exist", path,
                "give a material file ('version: 1' and 'material: {type: principled, ...}', as "
                "fit-material writes), or a recipe or rig.yaml with 'material:'");
  }
  const recipe::Dict root = recipe::Dict::Load(path);
  if (!root.Has("material")) {
    throw Error("the file has no 'material:' section", path,
                "write the material's keys under 'material:' (e.g. 'version: 1' then "
                "'material: {type: principled, metallic: 1, roughness: 0.35}'), or give a "
                "recipe or rig.yaml that has one");
  }
  bool material_file = true;
  for (const std::string& key : root.Keys()) {
    material_file = material_file && (key == "version" || key == "material");
  }
  // A material file proper: render's reader (version, includes, unknown keys).
  if (material_file) return ConstantMaterial(render::LoadMaterialFile(path), path);
  // A recipe or rig: its `material:` section, the rest ignored.
  return ParsePsMaterial(root.Child("material"));
}

}  // namespace flawforge::ps
