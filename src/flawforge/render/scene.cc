#include "flawforge/render/scene.h"

#include "flawforge/render/material_io.h"
#include "flawforge/util/error.h"

namespace flawforge::render {

void RenderOptions::Check() const {
  FF_CHECK_OPTION(width >= 0 && width <= 65536, "width", "use 0 (the camera's) or a pixel count");
  FF_CHECK_OPTION(height >= 0 && height <= 65536, "height",
                  "use 0 (the camera's) or a pixel count");
  integrator.Check();  // spp, bounces
  FF_CHECK_OPTION(threads >= 0, "threads", "use 0 (all cores) or a thread count");
}

SceneOptions ParseSceneSection(const recipe::Dict& section, uint64_t seed, bool read_threads) {
  SceneOptions s;
  s.seed = seed;
  if (!section.Has("part")) section.Fail("part", "the scene has no 'part:'", "describe the part");
  s.part = geometry::ParsePart(section.Child("part"));
  s.defects = geometry::ParseDefects3d(section);
  if (!section.Has("material")) {
    section.Fail("material", "the scene has no 'material:'",
                 "add e.g. 'material: {type: lambert}'");
  }
  // Inline keys or `{file: PATH}`; texture paths relative to the file that
  // names them, every map loaded once here to check it.
  MaterialFile material = ParseMaterialSection(section.Child("material"));
  s.material = std::move(material.material);
  s.textures = std::move(material.textures);
  if (!section.Has("camera")) section.Fail("camera", "the scene has no 'camera:'", "add a camera");
  const recipe::Dict camera = section.Child("camera");
  s.camera = ParseCamera(camera);
  if (!section.Has("lights")) {
    section.Fail("lights", "the scene has no 'lights:'", "add at least one light");
  }
  s.lights = ParseLights(section.ChildList("lights"));
  if (s.lights.empty()) section.Fail("lights", "'lights:' is empty", "add at least one light");

  const recipe::Dict r = section.Child("render");
  s.render.width = static_cast<int>(r.GetInt("width", 0));
  s.render.height = static_cast<int>(r.GetInt("height", 0));
  IntegratorOptions& integrator = s.render.integrator;
  integrator.spp = static_cast<int>(r.GetInt("spp", integrator.spp));
  integrator.bounces = static_cast<int>(r.GetInt("bounces", integrator.bounces));
  if (read_threads) {
    s.render.threads = static_cast<int>(r.GetInt("threads", s.render.threads));
  } else {
    s.render.threads = 1;  // left unread, so a recipe that sets it is told
  }
  r.Checked([&] { s.render.Check(); });
  // render.width/height set the image size unless the camera says otherwise.
  const auto apply_size = [&](const char* key, const char* camera_key, int value, int* field) {
    if (value == 0) return;
    if (camera.Has(camera_key) && *field != value) {
      r.Fail(key,
             std::string("render.") + key + " = " + std::to_string(value) + " but camera." +
                 camera_key + " = " + std::to_string(*field),
             "give the image size in one place only");
    }
    *field = value;
  };
  apply_size("width", "width_px", s.render.width, &s.camera.width_px);
  apply_size("height", "height_px", s.render.height, &s.camera.height_px);
  camera.Checked([&] { s.camera.Check(); });

  s.sensor = ParseSensor(section.Child("sensor"));
  s.sensor.seed = s.seed;
  return s;
}

SceneOptions ParseScene(const recipe::Dict& root) {
  if (!root.Has("version")) {
    root.Fail("version", "the scene recipe has no 'version'", "add 'version: 1' at the top");
  }
  const int version = static_cast<int>(root.GetInt("version", 1));
  if (version != 1) {
    root.Fail("version", "unsupported scene version " + std::to_string(version),
              "use 'version: 1'");
  }
  const int64_t seed = root.GetInt("seed", 0);
  if (seed < 0) root.Fail("seed", "must be >= 0", "use a non-negative integer seed");
  SceneOptions s = ParseSceneSection(root, static_cast<uint64_t>(seed), /*read_threads=*/true);
  s.version = version;
  root.ReportUnused();
  return s;
}

SceneOptions LoadScene(const std::string& path) { return ParseScene(recipe::Dict::Load(path)); }

BuiltScene BuildScene(const SceneOptions& options, uint64_t sample_index) {
  BuiltScene b;
  geometry::TriangleMesh mesh = geometry::MakePart(options.part);
  mesh.EnsureDefectArrays();
  if (!options.defects.entries.empty()) {
    b.defects = geometry::ApplyDefects(mesh, options.defects, options.seed, sample_index);
  }
  b.num_triangles = mesh.num_triangles();
  b.device = std::make_unique<Device>(DeviceOptions{.threads = options.render.threads});
  b.scene = std::make_unique<Scene>(*b.device);
  b.scene->AddMesh(std::move(mesh), "part");
  b.scene->Commit();
  b.camera = std::make_unique<Camera>(options.camera);
  const auto& la = options.camera.look_at_mm;
  const Eigen::Vector3d look_at =
      la.size() == 3 ? Eigen::Vector3d(la[0], la[1], la[2]) : Eigen::Vector3d::Zero();
  b.lights = MakeLights(options.lights, *b.camera, look_at);
  b.textures = TextureSet::Load(options.textures);
  return b;
}

IntegratorOptions MakeIntegratorOptions(const SceneOptions& options) {
  IntegratorOptions o = options.render.integrator;
  o.seed = options.seed;
  return o;
}

}  // namespace flawforge::render
