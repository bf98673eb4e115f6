// The flawforge side of bench/cycles_compare.sh: renders a scene recipe's
// capture with flawforge and writes what Blender needs to build the same
// scene (bench/cycles_scene.py):
//
//   OUT/mesh.bin     int32 num_vertices, int32 num_triangles, then float32
//                    positions (xyz, mm), float32 unit normals (xyz), int32
//                    triangle indices (CCW from outside), little-endian
//   OUT/scene.json   camera (orthographic: width of view, pose, image size),
//                    lights (world direction toward each, irradiance), material
//   OUT/ff_spp<N>/light_NN.npy   flawforge's linear images, float32 H×W×3 RGB,
//                    row 0 at the top
//
// and prints the median seconds of `reps` renders of the whole capture.
// Only what the comparison needs is supported: an orthographic camera given
// by field_of_view_mm with the default principal point, directional lights, a
// Principled material. Anything else is an error.
//
//   cycles_export SCENE.yaml OUT SIZE SPP [threads=2] [reps=1]
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <string>
#include <vector>

#include "flawforge/render/integrator.h"
#include "flawforge/render/scene.h"
#include "flawforge/util/error.h"
#include "flawforge/util/thread_pool.h"

namespace {

using flawforge::Error;

void WriteOrThrow(std::ofstream& out, const void* data, size_t bytes, const std::string& path) {
  out.write(static_cast<const char*>(data), static_cast<std::streamsize>(bytes));
  if (!out) throw Error("cannot write " + path, {}, "check the output folder");
}

// A float32 H×W×3 .npy (format 1.0) in RGB order from a CV_32FC3 BGR image.
void WriteNpyRgb(const std::string& path, const cv::Mat& bgr) {
  std::string header = "{'descr': '<f4', 'fortran_order': False, 'shape': (" +
                       std::to_string(bgr.rows) + ", " + std::to_string(bgr.cols) + ", 3), }";
  // Magic (6) + version (2) + length (2) + header + '\n' is a multiple of 64.
  while ((10 + header.size() + 1) % 64 != 0) header += ' ';
  header += '\n';
  std::ofstream out(path, std::ios::binary);
  const char magic[8] = {'\x93', 'N', 'U', 'M', 'P', 'Y', 1, 0};
  WriteOrThrow(out, magic, sizeof(magic), path);
  const uint16_t len = static_cast<uint16_t>(header.size());
  WriteOrThrow(out, &len, sizeof(len), path);
  WriteOrThrow(out, header.data(), header.size(), path);
  std::vector<float> rgb(static_cast<size_t>(bgr.rows) * bgr.cols * 3);
  size_t i = 0;
  for (int r = 0; r < bgr.rows; ++r) {
    const cv::Vec3f* row = bgr.ptr<cv::Vec3f>(r);
    for (int c = 0; c < bgr.cols; ++c) {
      rgb[i++] = row[c][2];
      rgb[i++] = row[c][1];
      rgb[i++] = row[c][0];
    }
  }
  WriteOrThrow(out, rgb.data(), rgb.size() * sizeof(float), path);
}

void WriteMeshBin(const std::string& path, const flawforge::geometry::TriangleMesh& mesh) {
  if (mesh.normals.size() != mesh.positions.size()) {
    throw Error("the mesh has no vertex normals", path, "this is a bug in the part builder");
  }
  std::ofstream out(path, std::ios::binary);
  const int32_t counts[2] = {static_cast<int32_t>(mesh.positions.size()),
                             static_cast<int32_t>(mesh.triangles.size())};
  WriteOrThrow(out, counts, sizeof(counts), path);
  WriteOrThrow(out, mesh.positions.data(), mesh.positions.size() * 3 * sizeof(float), path);
  WriteOrThrow(out, mesh.normals.data(), mesh.normals.size() * 3 * sizeof(float), path);
  for (const auto& t : mesh.triangles) {
    const int32_t idx[3] = {static_cast<int32_t>(t[0]), static_cast<int32_t>(t[1]),
                            static_cast<int32_t>(t[2])};
    WriteOrThrow(out, idx, sizeof(idx), path);
  }
}

std::string Vec(const std::vector<double>& v) {
  std::string s = "[";
  for (size_t i = 0; i < v.size(); ++i) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "%s%.9g", i ? ", " : "", v[i]);
    s += buf;
  }
  return s + "]";
}

int Run(int argc, char** argv) {
  using namespace flawforge;
  if (argc < 5) {
    std::fprintf(stderr, "usage: cycles_export SCENE.yaml OUT SIZE SPP [threads=2] [reps=1]\n");
    return 2;
  }
  const std::string out_dir = argv[2];
  const int size = std::atoi(argv[3]);
  const int spp = std::atoi(argv[4]);
  const int threads = argc > 5 ? std::atoi(argv[5]) : 2;
  const int reps = argc > 6 ? std::atoi(argv[6]) : 1;
  if (size < 1 || spp < 1 || threads < 1 || reps < 1) {
    throw Error("SIZE, SPP, threads and reps must be positive integers");
  }
  render::SceneOptions options = render::LoadScene(argv[1]);
  options.camera.width_px = size;
  options.camera.height_px = size;
  options.render.width = size;
  options.render.height = size;
  options.render.integrator.spp = spp;
  options.render.threads = threads;
  const render::CameraOptions& cam = options.camera;
  if (cam.type != "orthographic" || !(cam.field_of_view_mm > 0.0) || cam.cx_px || cam.cy_px ||
      !cam.camera_from_world.empty()) {
    throw Error("cycles_export needs an orthographic camera given by field_of_view_mm and a pose",
                argv[1], "use examples/plate_dent_render.yaml");
  }
  if (options.material.type != render::MaterialType::kPrincipled) {
    throw Error("cycles_export needs a principled material", argv[1]);
  }
  const render::BuiltScene built = render::BuildScene(options);
  for (const render::Light& l : built.lights) {
    if (l.kind != render::LightKind::kDirectional) {
      throw Error("cycles_export supports directional lights only", argv[1]);
    }
  }
  std::filesystem::create_directories(out_dir);
  WriteMeshBin(out_dir + "/mesh.bin", built.scene->mesh(0));

  const render::Material& m = options.material;
  std::ofstream js(out_dir + "/scene.json");
  js << "{\n  \"camera\": {\"ortho_scale_mm\": " << cam.field_of_view_mm
     << ", \"position_mm\": " << Vec(cam.position_mm) << ", \"look_at_mm\": " << Vec(cam.look_at_mm)
     << ", \"up\": " << Vec(cam.up) << ", \"size_px\": " << size << "},\n";
  js << "  \"material\": {\"base_color\": "
     << Vec({m.base_color[0], m.base_color[1], m.base_color[2]}) << ", \"metallic\": " << m.metallic
     << ", \"roughness\": " << m.roughness << ", \"specular\": " << m.specular_ior_level
     << ", \"ior\": " << m.ior << "},\n  \"lights\": [\n";
  for (size_t k = 0; k < built.lights.size(); ++k) {
    const render::Light& l = built.lights[k];
    js << "    {\"direction_world\": " << Vec({l.direction[0], l.direction[1], l.direction[2]})
       << ", \"irradiance\": " << Vec({l.power[0], l.power[1], l.power[2]}) << "}"
       << (k + 1 < built.lights.size() ? ",\n" : "\n");
  }
  js << "  ]\n}\n";
  if (!js) throw Error("cannot write " + out_dir + "/scene.json");

  ThreadPool pool(threads);
  std::vector<double> seconds;
  render::RenderedImages images;
  for (int r = 0; r < reps; ++r) {
    const auto t0 = std::chrono::steady_clock::now();
    images = render::RenderDirect(*built.scene, *built.camera, built.lights, options.material,
                                  render::MakeIntegratorOptions(options), pool, &built.textures);
    seconds.push_back(std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count());
  }
  std::sort(seconds.begin(), seconds.end());
  const std::string img_dir = out_dir + "/ff_spp" + std::to_string(spp);
  std::filesystem::create_directories(img_dir);
  for (size_t k = 0; k < images.images.size(); ++k) {
    char name[32];
    std::snprintf(name, sizeof(name), "/light_%02zu.npy", k);
    WriteNpyRgb(img_dir + name, images.images[k]);
  }
  std::printf(
      "flawforge size=%d lights=%zu spp=%d threads=%d median_s_per_capture=%.4f (reps=%d)\n", size,
      built.lights.size(), spp, threads, seconds[seconds.size() / 2], reps);
  return 0;
}

}  // namespace

int main(int argc, char** argv) {
  try {
    return Run(argc, argv);
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cycles_export: %s\n", e.what());
    return 1;
  }
}
