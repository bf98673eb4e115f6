// A PBR texture set on disk (a folder of maps as ambientCG, Poly Haven or
// other libraries ship them) turned into TextureOptions and a material file.
//
// Each image file (png, jpg, jpeg, exr, tif, tiff) is named by its map: the
// file stem is split into words at '_', '-', '.', ' ' and lower-cased, and
// the LAST word that names a map decides (so "metal_plate_diff_1k" is a colour
// map although the set is called "metal"):
//   base colour  color, colour, albedo, basecolor, base_color, diffuse, diff, col
//   roughness    roughness, rough
//   metallic     metalness, metallic, metal
//   normal       normal, nor, nrm, normalgl, normaldx (a following gl / dx
//                word, or the GL / DX suffix, gives the convention)
//   not used     displacement, disp, height, bump, ao, ambientocclusion, arm,
//                orm, opacity, emission, specular, spec, gloss, glossiness
// Examples: ambientCG "Metal012_1K-JPG_Color.jpg", "..._NormalGL.png";
// Poly Haven "metal_plate_diff_1k.jpg", "metal_plate_nor_gl_1k.exr"; generic
// "albedo.jpg", "normal.png".
#pragma once

#include <string>
#include <vector>

#include "flawforge/render/bsdf.h"
#include "flawforge/render/texture.h"

namespace flawforge::fit {

// What `flawforge texture-material` is asked to do.
struct TextureMaterialOptions {
  // The folder holding the maps.
  std::string folder;
  // Material type the maps go on: principled, conductor or lambert.
  std::string type = "principled";
  // uv or triplanar.
  std::string mapping = "uv";
  // Triplanar: size of one texture tile on the part, mm.
  float scale_mm = 10.0f;
  // UV: repeats per UV unit.
  float uv_scale = 1.0f;
  // opengl or directx, for a normal map whose name does not say (empty:
  // opengl, with a note).
  std::string normal_convention;
  // Throws flawforge::Error naming the bad field.
  void Check() const;
};

// The maps found in a folder.
struct TextureFolder {
  // Paths of the maps used (empty: none found) and how they are mapped.
  render::TextureOptions textures;
  // Where the normal map's convention came from ("name", "option" or
  // "assumed"; empty without a normal map).
  std::string normal_convention_source;
  // Files that were not used, each with the reason.
  std::vector<std::string> warnings;
  // What was assumed (e.g. the normal-map convention).
  std::vector<std::string> notes;
};

// Finds the maps in `options.folder`. Throws flawforge::Error when the folder
// is missing, holds no map at all, or two files could be the same map
// (naming both). Maps the material type does not use (a metallic map on a
// lambert material) and maps of no use to the renderer (displacement, ...)
// are listed in `warnings`. Every map found is loaded once to check it.
TextureFolder FindTextureFolder(const TextureMaterialOptions& options);

// The material the maps go on: `options.type` with its default constants.
render::Material TextureMaterialBase(const TextureMaterialOptions& options);

// FindTextureFolder + WriteMaterialFile to `output_path` (texture paths
// relative to it); logs the warnings and notes. Returns what was found.
TextureFolder WriteTextureMaterial(const TextureMaterialOptions& options,
                                   const std::string& output_path);

}  // namespace flawforge::fit
