// Material files: a material (and its texture maps) on its own, as the
// fitting commands write it and as scene recipes include it.
//
//   # written by flawforge fit-material
//   version: 1
//   material:
//     type: principled
//     base_color: [0.82, 0.8, 0.78]
//     metallic: 1
//     roughness: 0.31
//     textures: {roughness: roughness.png}
//
// The `material:` section is exactly a scene recipe's (docs/materials.md);
// texture paths are relative to the material file. A scene recipe includes a
// file with `material: {file: fitted.yaml}` (the path relative to the recipe;
// no other key beside `file`).
#pragma once

#include <string>

#include "flawforge/render/bsdf.h"
#include "flawforge/render/texture.h"

namespace flawforge::render {

// A material with its texture options (no texture paths: none used).
struct MaterialFile {
  Material material;
  TextureOptions textures;
};

// Reads a material file; texture paths come back resolved against its folder.
// Throws flawforge::Error (file:line) for a missing file, a bad or unknown key.
MaterialFile LoadMaterialFile(const std::string& path);

// Reads a recipe's `material:` section: either inline keys or `{file: PATH}`
// (then the file is loaded, PATH relative to the recipe). Marks the keys read.
MaterialFile ParseMaterialSection(const recipe::Dict& material);

// The YAML text of a material file for `material` and `textures` (only the
// keys of its type, every value written with enough digits to read back
// exactly). Texture paths are written as given: make them relative to the
// file's folder first. `comment` (may be empty or several lines) becomes the
// leading `# ...` lines.
std::string MaterialFileYaml(const Material& material, const TextureOptions& textures,
                             const std::string& comment);

// Writes MaterialFileYaml(...) to `path` atomically (temp + rename). Texture
// paths that are absolute or relative to the working directory are rewritten
// relative to `path`'s folder.
void WriteMaterialFile(const std::string& path, const Material& material,
                       const TextureOptions& textures, const std::string& comment);

}  // namespace flawforge::render
