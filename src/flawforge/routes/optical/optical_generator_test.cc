// Tests of the `optical` generator: a plate with one 50 µm dent rendered
// under an 8-light ring and solved back to a normal map.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <opencv2/core.hpp>
#include <opencv2/imgproc.hpp>

#include "flawforge/dataset/generator.h"
#include "flawforge/dataset/manifest.h"
#include "flawforge/dataset/patcher.h"
#include "flawforge/dataset/writer.h"
#include "flawforge/image/io.h"
#include "flawforge/pipeline/generate.h"
#include "flawforge/pipeline/info.h"
#include "flawforge/recipe/recipe.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/file.h"

namespace flawforge::optical {
namespace {

// The `optical:` section: small and fast (64 × 64, spp 2).
constexpr const char* kSection =
    R"(part: {type: plate, width_mm: 12, height_mm: 12, edge_length_mm: 0.5}
defects:
  - {type: dent, depth_um: 50, radius_mm: 1.2, profile: spherical_cap}
refine: {max_edge_um: 80}
material: {type: principled, base_color: [0.9, 0.9, 0.9], metallic: 1.0, roughness: 0.4}
camera: {type: orthographic, field_of_view_mm: 8, position_mm: [0, 0, 100],
         look_at_mm: [0, 0, 0], up: [0, 1, 0]}
lights:
  - {type: ring, count: 8, elevation_deg: 45, irradiance: 1.0}
render: {width: 64, height: 64, spp: 2}
sensor: {enabled: true, bit_depth: 16}
ps: {solver: robust}
)";

std::string Indented(const std::string& text) {
  std::string out = "  ";
  for (char c : text) {
    out += c;
    if (c == '\n') out += "  ";
  }
  return out;
}

struct Built {
  recipe::Dict root;
  std::unique_ptr<dataset::Generator> generator;
};

// The generator of an `optical:` section (every key read) with the recipe's seed.
Built Build(const std::string& section = kSection, uint64_t seed = 5) {
  Built b{recipe::Dict::Parse("optical:\n" + Indented(section), "recipe.yaml"), nullptr};
  dataset::GeneratorContext ctx;
  ctx.seed = seed;
  b.generator = dataset::MakeGenerator("optical", b.root.Child("optical"), ctx);
  b.root.ReportUnused();
  return b;
}

bool BitIdentical(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() &&
         std::memcmp(a.data, b.data, a.total() * a.elemSize()) == 0;
}

TEST(OpticalGeneratorTest, NormalMapMasksAndDepth) {
  const Built b = Build();
  const dataset::Sample s = b.generator->Generate(0);
  ASSERT_EQ(s.image.type(), CV_32FC3);
  ASSERT_EQ(s.image.size(), cv::Size(64, 64));
  EXPECT_EQ(s.encoding, image::ColorSpace::kLinear);
  EXPECT_EQ(s.bit_depth, 16);
  EXPECT_EQ(s.source, "optical:plate");
  EXPECT_NEAR(s.pixel_size_um, 8000.0 / 64.0, 1e-9);

  ASSERT_EQ(s.masks.size(), 1u);
  ASSERT_EQ(s.defects.size(), 1u);
  const cv::Mat& mask = s.masks[0];
  ASSERT_EQ(mask.type(), CV_8UC1);
  const int area = cv::countNonZero(mask);
  EXPECT_GT(area, 0);
  EXPECT_EQ(cv::countNonZero(mask == 0) + cv::countNonZero(mask == 255), 64 * 64);
  EXPECT_EQ(s.defects[0].type, "dent");
  EXPECT_NEAR(s.defects[0].max_depth_um, 50.0, 5.0);
  EXPECT_EQ(s.defects[0].area_px, area);

  // Off the defect (and a little away from it) the plate is flat: (0, 0, 1).
  cv::Mat near_defect;
  cv::dilate(mask, near_defect, cv::Mat::ones(7, 7, CV_8U));
  double worst_deg = 0.0;
  int checked = 0;
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      if (near_defect.at<uint8_t>(y, x) != 0) continue;
      const cv::Vec3f e = s.image.at<cv::Vec3f>(y, x);  // BGR = (z, y, x)
      const cv::Vec3d n(2.0 * e[2] - 1.0, 2.0 * e[1] - 1.0, 2.0 * e[0] - 1.0);
      const double cos_angle = n[2] / std::max(1e-9, cv::norm(n));
      worst_deg = std::max(worst_deg, std::acos(std::min(1.0, cos_angle)) * 180.0 / CV_PI);
      ++checked;
    }
  }
  EXPECT_GT(checked, 1000);
  EXPECT_LT(worst_deg, 5.0);
  // On the dent the normals tilt.
  double tilt_deg = 0.0;
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      if (mask.at<uint8_t>(y, x) == 0) continue;
      const cv::Vec3f e = s.image.at<cv::Vec3f>(y, x);
      tilt_deg = std::max(tilt_deg, std::acos(std::min(1.0, 2.0 * e[0] - 1.0)) * 180.0 / CV_PI);
    }
  }
  EXPECT_GT(tilt_deg, 2.0);
  std::printf("off-defect worst %.2f deg, dent max tilt %.2f deg, area %d px, max depth %.2f um\n",
              worst_deg, tilt_deg, area, s.defects[0].max_depth_um);
}

TEST(OpticalGeneratorTest, MaterialSolverFitsTheScenesMetal) {
  // The same glossy metal dent solved with `ps: {solver: material}`: the
  // scene's own BSDF is fitted, so the dent's normals tilt as much as the
  // geometry does (a 50 µm cap of radius 1.2 mm: at most atan(1.2 / 14.4) =
  // 4.8°), not the tens of degrees the Lambertian solvers give on metal.
  std::string section = kSection;
  section.replace(section.find("solver: robust"), 14, "solver: material");
  const Built built = Build(section);
  const auto& generator = built.generator;
  const dataset::Sample s = generator->Generate(0);
  EXPECT_EQ(s.params["solver"], "material");
  ASSERT_EQ(s.masks.size(), 1u);
  cv::Mat near_defect;
  cv::dilate(s.masks[0], near_defect, cv::Mat::ones(7, 7, CV_8U));
  double flat_worst = 0.0, flat_sum = 0.0, dent_tilt = 0.0;
  int flat = 0;
  for (int y = 0; y < 64; ++y) {
    for (int x = 0; x < 64; ++x) {
      const cv::Vec3f e = s.image.at<cv::Vec3f>(y, x);  // BGR = (z, y, x)
      const double tilt = std::acos(std::min(1.0, 2.0 * e[0] - 1.0)) * 180.0 / CV_PI;
      if (s.masks[0].at<uint8_t>(y, x) != 0) {
        dent_tilt = std::max(dent_tilt, tilt);
      } else if (near_defect.at<uint8_t>(y, x) == 0) {
        flat_worst = std::max(flat_worst, tilt);
        flat_sum += tilt;
        ++flat;
      }
    }
  }
  ASSERT_GT(flat, 1000);
  std::printf("material solver: flat mean %.3f worst %.3f deg, dent max tilt %.2f deg\n",
              flat_sum / flat, flat_worst, dent_tilt);
  EXPECT_LT(flat_sum / flat, 0.5);
  EXPECT_LT(flat_worst, 3.0);
  EXPECT_GT(dent_tilt, 3.0);
  EXPECT_LT(dent_tilt, 7.0);
}

// examples/blade_pod.yaml's sample 260: a 25 µm dent on the machined-metal
// blade under a ring at 60 degrees. Its solved normals once carried a wrong
// basin from a crease pixel of the dent's rim 15 px along the row (a warm
// chain started from a pixel that fits badly), and before near-tied lookups
// were refined, 35 degrees off along the row to the blade's edge: false
// defects right of every dent. The rows through the dent, right of its rim,
// must agree with the row just above the dent.
TEST(OpticalGeneratorTest, BladeRowsRightOfADentKeepTheirNormals) {
  const std::string section =
      R"(part: {type: blade, naca: "2412", chord_mm: 16, span_mm: 24, twist_root_deg: 0,
       twist_tip_deg: 8, fillet_radius_mm: 2, platform_margin_mm: 4}
defects:
  - type: dent
    region: pressure_side
    count: {choice: [0, 1]}
    depth_um: {uniform: [2, 60]}
    radius_mm: {uniform: [0.3, 1.0]}
refine: {max_edge_um: 25, margin_mm: 0.1}
material: {type: principled, base_color: [0.78, 0.77, 0.75], metallic: 1.0, roughness: 0.35}
camera: {type: orthographic, field_of_view_mm: 18, position_mm: [4, -100, 12],
         look_at_mm: [4, 0, 12], up: [0, 0, 1]}
lights:
  - {type: ring, count: 8, elevation_deg: 60, irradiance: 1.0}
render: {width: 256, height: 256, spp: 8, bounces: 0}
sensor: {enabled: true, exposure: 1.0, gain: 1.0, full_well_electrons: 10000,
         read_noise_electrons: 2, bit_depth: 16}
ps: {solver: material}
)";
  const Built built = Build(section, 4242);
  const auto& generator = built.generator;
  const dataset::Sample s = generator->Generate(260);
  ASSERT_EQ(s.masks.size(), 1u);
  const cv::Rect box = cv::boundingRect(s.masks[0]);
  ASSERT_GT(box.width, 10);
  const auto normal = [&](int y, int x) {
    const cv::Vec3f e = s.image.at<cv::Vec3f>(y, x);  // BGR = (z, y, x), (n + 1) / 2
    cv::Vec3d n(2.0 * e[2] - 1, 2.0 * e[1] - 1, 2.0 * e[0] - 1);
    return n / cv::norm(n);
  };
  const int above = box.y - 4;
  int off = 0, compared = 0;
  for (int y = box.y; y < box.y + box.height; ++y) {
    for (int x = box.x + box.width + 3; x < 240; ++x) {
      const double angle = std::acos(std::min(1.0, normal(y, x).dot(normal(above, x))));
      off += angle > 5.0 * CV_PI / 180.0 ? 1 : 0;
      ++compared;
    }
  }
  ASSERT_GT(compared, 1000);
  // A few crease pixels of the rim stay (3 when written); the chain was 15 px.
  EXPECT_LE(off, 8) << "of " << compared << " pixels right of the dent at " << box.x << ", "
                    << box.y;
}

TEST(OpticalGeneratorTest, DeterministicPerIndex) {
  const Built b = Build();
  const dataset::Sample a = b.generator->Generate(0), again = b.generator->Generate(0);
  EXPECT_TRUE(BitIdentical(a.image, again.image));
  EXPECT_TRUE(BitIdentical(a.depth_um, again.depth_um));
  ASSERT_EQ(a.masks.size(), again.masks.size());
  EXPECT_TRUE(BitIdentical(a.masks[0], again.masks[0]));
  const dataset::Sample other = b.generator->Generate(1);
  EXPECT_FALSE(BitIdentical(a.image, other.image));
  ASSERT_EQ(other.masks.size(), 1u);
  EXPECT_FALSE(BitIdentical(a.masks[0], other.masks[0]));  // placed elsewhere
}

// Writes a recipe of kSection with `count` samples and 32-px patches at
// `stride` into `dir`; returns the options to generate it into dir/out on 2 threads.
pipeline::GenerateOptions OpticalRecipe(const testing::ScratchDir& dir, int count, int stride) {
  const auto recipe_path = dir / "optical.yaml";
  std::ofstream(recipe_path) << "version: 1\nseed: 5\ncount: " << count
                             << "\ngenerator: optical\noptical:\n"
                             << Indented(kSection) << "\n"
                             << "patches: {size: 32, stride: " << stride
                             << ", ng_min_pixels: 10, ng_min_depth_um: 5}\n";
  pipeline::GenerateOptions o;
  o.recipe_path = recipe_path.string();
  o.output_dir = (dir / "out").string();
  o.threads = 2;
  o.progress = false;
  return o;
}

TEST(OpticalGeneratorTest, PipelineMakesNgPatches) {
  testing::ScratchDir dir;
  pipeline::GenerateOptions o = OpticalRecipe(dir, /*count=*/3, /*stride=*/16);
  const pipeline::GenerateResult r = pipeline::RunGenerate(o);
  EXPECT_EQ(r.generated, 3);
  const auto records = dataset::ReadManifestRecords(dir / "out" / "manifest.sqlite");
  ASSERT_EQ(records.size(), 3u);
  int64_t ng = 0;
  for (const auto& rec : records) {
    EXPECT_EQ(rec.channels, 3);
    EXPECT_EQ(rec.bit_depth, 16);
    for (const auto& patch : rec.patches) ng += patch.label == "NG" ? 1 : 0;
  }
  EXPECT_GT(ng, 0);
  std::printf("NG patches over 3 samples: %lld\n", static_cast<long long>(ng));
}

TEST(OpticalGeneratorTest, AnInputSectionIsAnUnknownKey) {
  // Route 2 reads no base images: `input:` is for the photo routes, and here
  // it is an error like any other unread key, not silently ignored.
  testing::ScratchDir dir;
  const pipeline::GenerateOptions o = OpticalRecipe(dir, /*count=*/1, /*stride=*/16);
  std::ofstream(o.recipe_path, std::ios::app) << "input: {builtin: {width: 64}}\n";
  try {
    pipeline::BuildPlan(recipe::LoadRecipe(o.recipe_path));
    ADD_FAILURE() << "input: accepted in an optical recipe";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("'input"), std::string::npos) << e.what();
    EXPECT_NE(e.where().find("optical.yaml"), std::string::npos) << e.where();
  }
}

TEST(OpticalGeneratorTest, HeightAndCurvatureLayers) {
  // A matte (Lambertian) plate, where least-squares normals are unbiased, so
  // the integrated height can be held to the dent's true depth. (On glossy
  // metal the solved normals, and so the heights, are steeper than the part.)
  std::string section = kSection;
  const std::string glossy =
      "material: {type: principled, base_color: [0.9, 0.9, 0.9], metallic: 1.0, roughness: 0.4}";
  section.replace(section.find(glossy), glossy.size(),
                  "material: {type: lambert, albedo: [0.8, 0.8, 0.8]}");
  section.replace(section.find("solver: robust"), 14, "solver: lambertian");
  const Built built = Build(section);
  const auto& generator = built.generator;
  const dataset::Sample s = generator->Generate(0);
  ASSERT_EQ(s.layers.size(), 3u);
  EXPECT_EQ(s.layers[0].name, "height");
  EXPECT_EQ(s.layers[1].name, "curvature_mean");
  EXPECT_EQ(s.layers[2].name, "curvature_gauss");
  for (const auto& layer : s.layers) {
    EXPECT_EQ(layer.image.type(), CV_32FC1) << layer.name;
    EXPECT_EQ(layer.image.size(), s.image.size()) << layer.name;
    EXPECT_TRUE(layer.float_exr) << layer.name;
  }
  EXPECT_EQ(s.layers[0].unit, "um");
  // The dent is a 50 µm hollow: its deepest half lies well below the plate around it.
  const cv::Mat& height = s.layers[0].image;
  const cv::Mat deep = s.depth_um > 0.5 * s.defects[0].max_depth_um;
  cv::Mat around;
  cv::dilate(s.masks[0], around, cv::Mat::ones(9, 9, CV_8U));
  around &= ~s.masks[0];
  const double deep_h = cv::mean(height, deep)[0], around_h = cv::mean(height, around)[0];
  EXPECT_LT(deep_h, around_h - 20.0);
  EXPECT_GT(deep_h, around_h - 60.0);
  // Its bottom is concave (mean curvature < 0).
  const double h_bottom = cv::mean(s.layers[1].image, deep)[0];
  EXPECT_LT(h_bottom, 0.0);
  std::printf("dent bottom %.1f um below its rim, mean curvature there %.2e /um\n",
              around_h - deep_h, h_bottom);
}

TEST(OpticalGeneratorTest, OutputsChooseTheLayers) {
  const std::string section =
      std::string(kSection) + "outputs: {height: false, curvature: false, captures: true}\n";
  const Built built = Build(section);
  const auto& generator = built.generator;
  const dataset::Sample s = generator->Generate(0);
  ASSERT_EQ(s.layers.size(), 8u);
  EXPECT_EQ(s.layers[0].name, "capture_00");
  EXPECT_EQ(s.layers[7].name, "capture_07");
  EXPECT_FALSE(s.layers[3].float_exr);
  EXPECT_EQ(s.layers[3].bit_depth, 16);
  EXPECT_EQ(s.layers[3].Extension(), ".png");
  // A lit plate: the captures are not black.
  EXPECT_GT(cv::mean(s.layers[3].image)[0], 0.01);

  EXPECT_THROW(Build(std::string(kSection) + "outputs: {heigth: true}\n"), Error);
}

TEST(OpticalGeneratorTest, LayersGoThroughEveryWriterWithTheirPatches) {
  testing::ScratchDir dir;
  pipeline::GenerateOptions o = OpticalRecipe(dir, /*count=*/2, /*stride=*/32);
  pipeline::RunGenerate(o);
  const fs::path out = dir / "out";
  const auto records = dataset::ReadManifestRecords(out / "manifest.sqlite");
  ASSERT_EQ(records.size(), 2u);
  const auto& rec = records[0];
  ASSERT_EQ(rec.layer_paths.size(), 3u);
  EXPECT_EQ(rec.layer_paths[0].first, "height");
  EXPECT_EQ(rec.layer_paths[0].second, "samples/00000/00000000_height.exr");
  std::map<std::string, std::string> sha;
  for (const auto& f : rec.files) sha[f.path] = f.sha256;
  // Every file of the record exists with its checksum.
  for (const auto& [path, hash] : sha) {
    EXPECT_EQ(Sha256Hex(ReadFile(out / path)), hash) << path;
  }
  const cv::Mat full = image::Read((out / rec.layer_paths[0].second).string());
  ASSERT_EQ(full.type(), CV_32FC1);
  ASSERT_FALSE(rec.patches.empty());
  for (const auto& p : rec.patches) {
    const std::string stem = dataset::PatchStem(rec.index, p.index);
    const std::string item = rec.split + "/" + p.label + "/" + stem;
    for (const char* layer : {"height", "curvature_mean", "curvature_gauss"}) {
      const std::string path = "imagefolder/layers/" + std::string(layer) + "/" + item + ".exr";
      ASSERT_TRUE(sha.count(path)) << path;
    }
    const std::string mv =
        "mvtec/layers/height/" +
        (p.Category() == "good" ? (rec.split == "train" ? "train" : "test") + std::string("/good/")
                                : "test/" + p.Category() + "/") +
        stem + ".exr";
    ASSERT_TRUE(sha.count(mv)) << mv;
    // A patch of a layer is that layer's crop, bit for bit.
    const cv::Mat patch =
        image::Read((out / ("imagefolder/layers/height/" + item + ".exr")).string());
    EXPECT_TRUE(BitIdentical(patch, full(p.rect).clone())) << item;
  }
  // COCO names the layer files of each image.
  const auto coco = nlohmann::json::parse(ReadFile(out / "coco/annotations.json"));
  EXPECT_EQ(coco["images"][0]["layers"]["height"], "samples/00000/00000000_height.exr");
  EXPECT_EQ(coco["images"][1]["layers"]["curvature_gauss"],
            "samples/00000/00000001_curvature_gauss.exr");

  // `flawforge info` counts defects per type and depth bin, and the layers.
  const pipeline::DatasetInfo info = pipeline::ReadDatasetInfo(out);
  int64_t defects = 0;
  for (const auto& r : records) defects += static_cast<int64_t>(r.defects.size());
  ASSERT_GT(defects, 0);
  int64_t binned = 0;
  for (const auto& [type, by_bin] : info.defects_by_type_and_bin) {
    int64_t n = 0;
    for (const auto& [bin, count] : by_bin) {
      EXPECT_GE(bin, 0);  // optical defects have depths
      n += count;
    }
    EXPECT_EQ(n, info.defects_by_type.at(type)) << type;
    binned += n;
  }
  EXPECT_EQ(binned, defects);
  // Each ~50 µm dent is counted in the bin of its max depth (default edges 10, 25, 50, ...).
  for (const auto& r : records) {
    ASSERT_EQ(r.defects.size(), 1u);
    const int bin = dataset::DepthBin(r.defects[0].max_depth_um, info.depth_bins_um);
    EXPECT_TRUE(bin == 2 || bin == 3) << r.defects[0].max_depth_um;
    EXPECT_GE(info.defects_by_type_and_bin.at("dent").at(bin), 1);
  }
  EXPECT_EQ(info.samples_by_layer.at("height"), 2);
  EXPECT_EQ(info.samples_by_layer.at("curvature_gauss"), 2);
  const std::string text = pipeline::FormatInfo(info);
  EXPECT_NE(text.find("defects by depth bin"), std::string::npos) << text;
  EXPECT_NE(text.find("dent:"), std::string::npos) << text;
  EXPECT_NE(text.find("layers  curvature_gauss 2  curvature_mean 2  height 2"), std::string::npos)
      << text;
  EXPECT_EQ(pipeline::InfoToJson(info)["samples_by_layer"]["height"], 2);

  // The same bytes on one thread, and after a merge of two shards.
  o.output_dir = (dir / "t1").string();
  o.threads = 1;
  pipeline::RunGenerate(o);
  EXPECT_EQ(testing::TreeHashes(out), testing::TreeHashes(dir / "t1"));
  for (int k = 0; k < 2; ++k) {
    o.output_dir = (dir / ("shard" + std::to_string(k))).string();
    o.shard_index = k;
    o.shard_count = 2;
    pipeline::RunGenerate(o);
  }
  pipeline::RunMerge({(dir / "shard0").string(), (dir / "shard1").string()},
                     (dir / "merged").string());
  EXPECT_EQ(testing::TreeHashes(out), testing::TreeHashes(dir / "merged"));
}

}  // namespace
}  // namespace flawforge::optical
