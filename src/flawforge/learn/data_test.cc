#include "flawforge/learn/data.h"

#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <map>
#include <opencv2/imgcodecs.hpp>
#include <set>
#include <tuple>

#include "flawforge/dataset/manifest.h"
#include "flawforge/image/io.h"
#include "flawforge/testing/test_util.h"
#include "flawforge/util/error.h"
#include "flawforge/util/rng.h"

namespace flawforge::learn {
namespace {

using testing::ScratchDir;

// A normal map (RGB = (n + 1) / 2, x right, y up) of the height field h(u, v)
// on a square grid centred on the image (u right, v up, in pixels).
cv::Mat NormalMapOf(const std::function<double(double, double)>& h, int size) {
  cv::Mat img(size, size, CV_32FC3);
  const double c = (size - 1) / 2.0, e = 1e-4;
  for (int row = 0; row < size; ++row) {
    for (int col = 0; col < size; ++col) {
      const double u = col - c, v = c - row;
      const double hu = (h(u + e, v) - h(u - e, v)) / (2 * e);
      const double hv = (h(u, v + e) - h(u, v - e)) / (2 * e);
      const double len = std::sqrt(hu * hu + hv * hv + 1.0);
      const double n[3] = {-hu / len, -hv / len, 1.0 / len};
      for (int k = 0; k < 3; ++k) {
        img.at<cv::Vec3f>(row, col)[k] = static_cast<float>((n[k] + 1.0) * 0.5);
      }
    }
  }
  return img;
}

double MaxAbsDiff(const cv::Mat& a, const cv::Mat& b) { return cv::norm(a, b, cv::NORM_INF); }

TEST(Augment, NormalMapVectorsTurnWithTheImage) {
  // An off-centre bump on a tilted plane: no symmetry that could hide a wrong sign.
  const auto h = [](double u, double v) {
    return 6.0 * std::exp(-((u - 5) * (u - 5) + (v - 2) * (v - 2)) / 20.0) + 0.3 * u - 0.1 * v;
  };
  const int size = 21;
  const cv::Mat base = NormalMapOf(h, size);
  for (int hflip = 0; hflip < 2; ++hflip) {
    for (int vflip = 0; vflip < 2; ++vflip) {
      for (int rot = 0; rot < 4; ++rot) {
        Augment a;
        a.hflip = hflip != 0;
        a.vflip = vflip != 0;
        a.rot90 = rot;
        // The transformed surface: h'(p) = h(T^-1 p), T = rot^k . vflip . hflip.
        const auto h2 = [&](double u, double v) {
          for (int k = 0; k < rot; ++k) {  // undo a counter-clockwise quarter turn
            const double t = u;
            u = v;
            v = -t;
          }
          if (vflip) v = -v;
          if (hflip) u = -u;
          return h(u, v);
        };
        const cv::Mat want = NormalMapOf(h2, size);
        const cv::Mat got = ApplyAugment(base, a, /*normal_map=*/true);
        EXPECT_LT(MaxAbsDiff(got, want), 1e-5) << hflip << vflip << rot;
        // (Two flips are a half turn; with two more quarter turns nothing moves.)
        const bool identity = hflip == vflip && (rot + 2 * hflip) % 4 == 0;
        if (!identity) {
          // Moving pixels without turning the vectors is wrong for normal maps.
          EXPECT_GT(MaxAbsDiff(ApplyAugment(base, a, false), want), 0.05) << hflip << vflip << rot;
        }
      }
    }
  }
}

TEST(Augment, PlainImagesOnlyMove) {
  cv::Mat img(4, 6, CV_32FC3);
  cv::randu(img, 0.0f, 1.0f);
  Augment a;
  a.hflip = true;
  cv::Mat want;
  cv::flip(img, want, 1);
  EXPECT_EQ(MaxAbsDiff(ApplyAugment(img, a, false), want), 0.0);
  a = Augment();
  a.rot90 = 1;
  cv::rotate(img, want, cv::ROTATE_90_COUNTERCLOCKWISE);
  EXPECT_EQ(MaxAbsDiff(ApplyAugment(img, a, false), want), 0.0);
}

TEST(Augment, DrawIsDeterministicAndCoversEveryCase) {
  Rng r1(7, 3, Stream::kInput), r2(7, 3, Stream::kInput);
  int seen[2][2][4] = {};
  for (int i = 0; i < 400; ++i) {
    const Augment a = DrawAugment(r1, "flip_rot"), b = DrawAugment(r2, "flip_rot");
    EXPECT_EQ(a.hflip, b.hflip);
    EXPECT_EQ(a.rot90, b.rot90);
    ++seen[a.hflip][a.vflip][a.rot90];
  }
  for (auto& x : seen)
    for (auto& y : x)
      for (int n : y) EXPECT_GT(n, 0);
  Rng r3(7, 3, Stream::kInput);
  const Augment f = DrawAugment(r3, "flip");
  EXPECT_EQ(f.rot90, 0);
  const Augment none = DrawAugment(r3, "none");
  EXPECT_FALSE(none.hflip || none.vflip || none.rot90);
}

void WritePng(const fs::path& p, const cv::Mat& m) {
  fs::create_directories(p.parent_path());
  ASSERT_TRUE(cv::imwrite(p.string(), m));
}

cv::Mat Solid(int value, int size = 8, int type = CV_8UC3) {
  return cv::Mat(size, size, type, cv::Scalar::all(value));
}

TEST(OpenDataset, ImageFolder) {
  ScratchDir dir;
  WritePng(dir / "OK/a.png", Solid(10));
  WritePng(dir / "OK/b.png", Solid(20));
  WritePng(dir / "NG/c.png", Solid(200));
  fs::create_directories(dir / "NG/.hidden");
  const Dataset ds = OpenDataset(dir.path().string());
  EXPECT_EQ(ds.layout, "imagefolder");
  ASSERT_EQ(ds.items.size(), 3u);
  EXPECT_EQ(ClassCounts(ds.items)[0], 2);
  EXPECT_EQ(ClassCounts(ds.items)[1], 1);
  EXPECT_EQ(ds.items[0].name, "OK/a.png");
  EXPECT_FALSE(ds.normal_map);
  EXPECT_EQ(TestItems(ds).size(), 3u);
}

TEST(OpenDataset, LinkedImagesAreNamedWhereTheyAreLinked) {
  // The same images linked into two folders elsewhere: the same names, so
  // the same validation split and model, wherever the folder lies.
  ScratchDir dir;
  WritePng(dir / "store/a.png", Solid(10));
  WritePng(dir / "store/c.png", Solid(200));
  for (const std::string root : {"one", "deeper/two"}) {
    fs::create_directories(dir / root / "OK");
    fs::create_directories(dir / root / "NG");
    fs::create_symlink(dir / "store/a.png", dir / root / "OK/a.png");
    fs::create_symlink(dir / "store/c.png", dir / root / "NG/c.png");
  }
  const Dataset one = OpenDataset((dir / "one").string());
  const Dataset two = OpenDataset((dir / "deeper/two").string());
  ASSERT_EQ(one.items.size(), 2u);
  ASSERT_EQ(two.items.size(), 2u);
  for (size_t i = 0; i < 2; ++i) EXPECT_EQ(one.items[i].name, two.items[i].name);
  std::set<std::string> names;
  for (const Item& it : one.items) names.insert(it.name);
  EXPECT_EQ(names, (std::set<std::string>{"NG/c.png", "OK/a.png"}));
}

TEST(OpenDataset, ImageFolderDefectTypesAndMasksBeside) {
  ScratchDir dir;
  WritePng(dir / "OK/a.png", Solid(10));
  WritePng(dir / "NG/plain.png", Solid(200));
  WritePng(dir / "NG/Blowhole/b1.jpg", Solid(100));
  WritePng(dir / "NG/Blowhole/b1.png", Solid(255, 8, CV_8UC1));  // NAME.png beside NAME.jpg
  WritePng(dir / "NG/Blowhole/b2.png", Solid(100));
  WritePng(dir / "NG/Crack/c1.png", Solid(100));
  WritePng(dir / "NG/Crack/c1_mask.png", Solid(255, 8, CV_8UC1));
  WritePng(dir / "NG/Crack/lonely_mask.png", Solid(100));  // no NAME.*: an image
  const Dataset ds = OpenDataset(dir.path().string());
  std::map<std::string, const Item*> by;
  for (const auto& it : ds.items) by[it.name] = &it;
  ASSERT_EQ(ds.items.size(), 6u);
  ASSERT_EQ(by.count("NG/Blowhole/b1.jpg"), 1u);
  EXPECT_EQ(by.count("NG/Blowhole/b1.png"), 0u);
  EXPECT_EQ(by.count("NG/Crack/c1_mask.png"), 0u);
  EXPECT_EQ(by.at("NG/Blowhole/b1.jpg")->types, std::vector<std::string>{"Blowhole"});
  EXPECT_EQ(fs::path(by.at("NG/Blowhole/b1.jpg")->mask_paths.at(0)).filename(), "b1.png");
  EXPECT_TRUE(by.at("NG/Blowhole/b2.png")->mask_paths.empty());
  EXPECT_EQ(fs::path(by.at("NG/Crack/c1.png")->mask_paths.at(0)).filename(), "c1_mask.png");
  EXPECT_EQ(by.at("NG/Crack/lonely_mask.png")->types, std::vector<std::string>{"Crack"});
  EXPECT_TRUE(by.at("NG/plain.png")->types.empty());
  EXPECT_EQ(by.at("NG/plain.png")->label, 1);
  EXPECT_TRUE(by.at("OK/a.png")->types.empty());
}

TEST(Tiles, ParseAndCheck) {
  EXPECT_EQ(ParseTiles("128").size, 128);
  EXPECT_EQ(ParseTiles("128").step(), 128);
  EXPECT_EQ(ParseTiles("128:64").step(), 64);
  EXPECT_EQ(TilesText(ParseTiles("128:64")), "128:64");
  EXPECT_FALSE(ParseTiles("none").enabled());
  EXPECT_EQ(TilesText(TileOptions()), "none");
  for (const char* bad : {"", "x", "128:", "128:0", "128:200", "-5", "4", "128:64:2", "12.5"}) {
    EXPECT_THROW(ParseTiles(bad), Error) << bad;
  }
}

TEST(Tiles, GeometryCoversEveryPixelAndEndsAtTheBorder) {
  for (const auto& [w, h, spec] :
       std::vector<std::tuple<int, int, std::string>>{{300, 200, "128"},
                                                      {256, 256, "128"},
                                                      {300, 130, "100:60"},
                                                      {90, 500, "128"},
                                                      {50, 40, "64"},
                                                      {128, 129, "128:32"}}) {
    const TileOptions t = ParseTiles(spec);
    const auto rects = TileRects(w, h, t);
    cv::Mat covered = cv::Mat::zeros(h, w, CV_8U);
    for (const auto& r : rects) {
      EXPECT_EQ(r.size(), cv::Size(t.size, t.size));
      EXPECT_GE(r.x, 0);
      EXPECT_GE(r.y, 0);
      // Inside the image along every axis that is at least one tile long.
      if (w >= t.size) {
        EXPECT_LE(r.x + r.width, w) << spec;
      }
      if (h >= t.size) {
        EXPECT_LE(r.y + r.height, h) << spec;
      }
      covered(r & cv::Rect(0, 0, w, h)).setTo(1);
    }
    EXPECT_EQ(cv::countNonZero(covered), w * h) << w << "x" << h << " " << spec;
  }
  // 300 px by 128: origins 0, 128 and the last moved back to end at 300.
  const auto r = TileRects(300, 128, ParseTiles("128"));
  ASSERT_EQ(r.size(), 3u);
  EXPECT_EQ(r[1].x, 128);
  EXPECT_EQ(r[2].x, 300 - 128);
  // An exact multiple needs no extra tile; a stride of half the tile doubles them.
  EXPECT_EQ(TileRects(256, 256, ParseTiles("128")).size(), 4u);
  EXPECT_EQ(TileRects(256, 128, ParseTiles("128:64")).size(), 3u);
  // Smaller than a tile: one tile, reaching past the border.
  const auto small = TileRects(50, 40, ParseTiles("64"));
  ASSERT_EQ(small.size(), 1u);
  EXPECT_EQ(small[0], cv::Rect(0, 0, 64, 64));
}

TEST(Tiles, ItemsOfSmallImagesArePaddedByMirroringAndScoresTakeTheMax) {
  ScratchDir dir;
  cv::Mat img(6, 20, CV_8UC1);
  for (int y = 0; y < img.rows; ++y)
    for (int x = 0; x < img.cols; ++x) img.at<uint8_t>(y, x) = static_cast<uint8_t>(10 * y + x);
  WritePng(dir / "a.png", img);
  WritePng(dir / "b.png", Solid(7, 8, CV_8UC1));
  Item a, b;
  a.path = (dir / "a.png").string();
  a.name = "a.png";
  a.label = 1;
  a.types = {"pit"};
  b.path = (dir / "b.png").string();
  b.name = "b.png";
  const auto tiles = TileItems({a, b}, ParseTiles("8"));
  // a: x origins 0, 8, 12, one row reaching past 6 rows; b: one tile.
  ASSERT_EQ(tiles.size(), 4u);
  EXPECT_EQ(tiles[2].crop, cv::Rect(12, 0, 8, 8));
  EXPECT_EQ(tiles[2].group, "a.png");
  EXPECT_EQ(tiles[2].name, "a.png#t002");
  EXPECT_EQ(tiles[2].label, 1);
  EXPECT_EQ(tiles[2].types, a.types);
  EXPECT_TRUE(tiles[2].pad);
  EXPECT_EQ(tiles[3].group, "b.png");
  EXPECT_FALSE(tiles[3].pad);  // exactly one tile
  const cv::Mat in = LoadInput(tiles[1], MakeInputSpec(8, 1, false));
  ASSERT_EQ(in.size(), cv::Size(8, 8));
  // Rows 6 and 7 mirror rows 4 and 3 (reflect-101: no repeated border row).
  for (int x = 0; x < 8; ++x) {
    EXPECT_FLOAT_EQ(in.at<float>(5, x), img.at<uint8_t>(5, 8 + x) / 255.0f);
    EXPECT_FLOAT_EQ(in.at<float>(6, x), img.at<uint8_t>(4, 8 + x) / 255.0f);
    EXPECT_FLOAT_EQ(in.at<float>(7, x), img.at<uint8_t>(3, 8 + x) / 255.0f);
  }
  // A crop past the image without `pad` is still an error.
  Item outside = tiles[1];
  outside.pad = false;
  EXPECT_THROW(LoadInput(outside, MakeInputSpec(8, 1, false)), Error);
  EXPECT_EQ(MaxOverTiles({a, b}, tiles, {0.2, 0.9, 0.4, 0.3}), (std::vector<double>{0.9, 0.3}));
}

TEST(Tiles, TrainingLabelsComeFromMasks) {
  ScratchDir dir;
  // 48 x 16, tiles of 16: three tiles. The defect covers 30 pixels in tile 0,
  // 2 pixels in tile 1 (a sliver: left out), none in tile 2.
  WritePng(dir / "ng.png", Solid(100, 48, CV_8UC1)(cv::Rect(0, 0, 48, 16)));
  cv::Mat mask = cv::Mat::zeros(16, 48, CV_8UC1);
  mask(cv::Rect(1, 1, 15, 2)).setTo(255);  // 30 px in tile 0
  mask(cv::Rect(16, 1, 1, 2)).setTo(255);  // 2 px in tile 1
  WritePng(dir / "ng_mask.png", mask);
  // A small defect (6 px < ng_min_pixels 20): the tile holding all of it is NG.
  WritePng(dir / "small.png", Solid(100, 16, CV_8UC1));
  cv::Mat small_mask = cv::Mat::zeros(16, 16, CV_8UC1);
  small_mask(cv::Rect(3, 3, 3, 2)).setTo(255);
  WritePng(dir / "small_mask.png", small_mask);
  WritePng(dir / "ok.png", Solid(100, 32, CV_8UC1));
  WritePng(dir / "nomask.png", Solid(100, 32, CV_8UC1));
  WritePng(dir / "wrong_mask.png", Solid(255, 8, CV_8UC1));
  auto item = [&](const std::string& n, int label, const std::string& mask_name) {
    Item it;
    it.path = (dir / n).string();
    it.name = n;
    it.label = label;
    it.depth_um = label ? 30.0 : std::nan("");
    if (!mask_name.empty()) it.mask_paths = {(dir / mask_name).string()};
    return it;
  };
  int64_t unlabelled = 0;
  const auto tiles =
      LabelledTiles({item("ng.png", 1, "ng_mask.png"), item("small.png", 1, "small_mask.png"),
                     item("ok.png", 0, ""), item("nomask.png", 1, "")},
                    ParseTiles("16"), &unlabelled);
  EXPECT_EQ(unlabelled, 1);  // nomask.png: its tiles cannot be labelled
  std::map<std::string, int> label;
  for (const auto& t : tiles) label[t.name] = t.label;
  const std::map<std::string, int> want = {
      {"ng.png#t000", 1}, {"ng.png#t002", 0}, {"small.png#t000", 1}, {"ok.png#t000", 0},
      {"ok.png#t001", 0}, {"ok.png#t002", 0}, {"ok.png#t003", 0}};
  EXPECT_EQ(label, want);
  for (const auto& t : tiles) {
    if (t.label == 0) {
      EXPECT_TRUE(std::isnan(t.depth_um)) << t.name;
    }
  }
  // More defect pixels are needed with a higher ng_min_pixels: tile 0 (30 px) drops out at 40.
  TileOptions strict = ParseTiles("16");
  strict.ng_min_pixels = 40;
  const auto s = LabelledTiles({item("ng.png", 1, "ng_mask.png")}, strict, nullptr);
  ASSERT_EQ(s.size(), 1u);
  EXPECT_EQ(s[0].name, "ng.png#t002");
  // A mask of the wrong size is an error that names the mask.
  try {
    LabelledTiles({item("ng.png", 1, "wrong_mask.png")}, ParseTiles("16"), nullptr);
    ADD_FAILURE() << "no error";
  } catch (const Error& e) {
    EXPECT_NE(std::string(e.what()).find("wrong_mask.png"), std::string::npos) << e.what();
  }
}

TEST(Tiles, ShiftsKeepEachTilesLabel) {
  ScratchDir dir;
  // 64 x 32, tiles of 16 on a grid of 16; a 4 x 4 defect at (20, 10).
  cv::Mat img = Solid(100, 64, CV_8UC1)(cv::Rect(0, 0, 64, 32)).clone();
  cv::Mat mask = cv::Mat::zeros(32, 64, CV_8UC1);
  mask(cv::Rect(20, 10, 4, 4)).setTo(255);
  img.setTo(200, mask);
  WritePng(dir / "ng.png", img);
  WritePng(dir / "ng_mask.png", mask);
  Item it;
  it.path = (dir / "ng.png").string();
  it.name = "ng.png";
  it.label = 1;
  it.mask_paths = {(dir / "ng_mask.png").string()};
  TileOptions opt = ParseTiles("16");
  const auto still = LabelledTiles({it}, opt, nullptr);
  for (const auto& t : still) EXPECT_TRUE(t.shifts.empty()) << t.name;
  const auto moved = LabelledTiles({it}, opt, nullptr, /*max_shift=*/8);
  ASSERT_EQ(moved.size(), still.size());
  int ng_shifts = 0;
  for (const auto& t : moved) {
    for (const cv::Point& d : t.shifts) {
      const cv::Rect r = t.crop + d;
      // Inside the image, and the label the same by the masks' rule (16 px: all of it).
      ASSERT_EQ(r & cv::Rect(0, 0, 64, 32), r) << t.name << " " << d;
      const int defect = cv::countNonZero(mask(r));
      EXPECT_EQ(t.label == 1 ? defect == 16 : defect == 0, true) << t.name << " " << d;
      EXPECT_LE(std::abs(d.x), 8);
      EXPECT_LE(std::abs(d.y), 8);
    }
    if (t.label == 1) ng_shifts = static_cast<int>(t.shifts.size());
  }
  // The NG tile (x 16..32, y 0..16) keeps the whole defect (x 20..24, y 10..14)
  // for dx in [-8, 4] and dy in [0, 8] (not above the image), on a grid of 2:
  // 7 x 5 offsets.
  EXPECT_EQ(ng_shifts, 35);
  // A loader draws the shifted tile: an OK tile moved onto nothing new is
  // the same surface; the NG tile moved keeps its defect pixels.
  const InputSpec spec = MakeInputSpec(16, 1, false);
  BatchLoader loader(moved, spec, 1, 0);
  std::vector<float> a(static_cast<size_t>(loader.item_floats())), b(a.size());
  Augment shift;
  shift.shift = 0.999;
  for (size_t i = 0; i < moved.size(); ++i) {
    if (moved[i].label != 1) continue;
    loader.Fill({static_cast<int64_t>(i)}, {}, a.data());
    loader.Fill({static_cast<int64_t>(i)}, {shift}, b.data());
    EXPECT_NE(a, b);  // the last offset, (4, 8): the defect moved within the tile
  }
}

TEST(Augment, ShiftAndJitterDrawOnlyWhenAsked) {
  Rng r1(5, 1, Stream::kInput), r2(5, 1, Stream::kInput);
  for (int i = 0; i < 50; ++i) {
    const Augment a = DrawAugment(r1, "flip_rot"), b = DrawAugment(r2, "flip_rot", false, 0.0);
    EXPECT_EQ(a.hflip, b.hflip);
    EXPECT_EQ(a.vflip, b.vflip);
    EXPECT_EQ(a.rot90, b.rot90);
    EXPECT_LT(b.shift, 0.0);
    EXPECT_FALSE(b.photometric());
  }
  Rng r3(5, 2, Stream::kInput);
  double lo = 10, hi = 0;
  for (int i = 0; i < 400; ++i) {
    const Augment a = DrawAugment(r3, "none", true, 0.25);
    EXPECT_GE(a.shift, 0.0);
    EXPECT_LT(a.shift, 1.0);
    EXPECT_GE(a.gain, 1.0 / 1.25 - 1e-12);
    EXPECT_LE(a.gain, 1.25 + 1e-12);
    EXPECT_LE(std::abs(a.offset), 0.125);
    lo = std::min(lo, a.gain);
    hi = std::max(hi, a.gain);
  }
  EXPECT_LT(lo, 0.85);
  EXPECT_GT(hi, 1.15);
  // Applied by the loader: values scaled about mid-grey and clamped to [0, 1].
  ScratchDir dir;
  WritePng(dir / "g.png", Solid(51, 8, CV_8UC1));  // 0.2
  Item it;
  it.path = (dir / "g.png").string();
  it.name = "g";
  const InputSpec spec = MakeInputSpec(8, 1, false);
  BatchLoader loader({it}, spec, 1, 0);
  std::vector<float> x(static_cast<size_t>(loader.item_floats()));
  Augment j;
  j.gain = 2.0;
  j.offset = 0.1;
  loader.Fill({0}, {j}, x.data());
  const float want =
      (std::clamp(2.0f * (0.2f - 0.5f) + 0.5f + 0.1f, 0.0f, 1.0f) - spec.mean[0]) / spec.std[0];
  EXPECT_NEAR(x[0], want, 1e-5);
}

TEST(OpenDataset, BadFoldersAreErrors) {
  ScratchDir dir;
  EXPECT_THROW(OpenDataset((dir / "missing").string()), Error);
  WritePng(dir / "only_ok/OK/a.png", Solid(1));
  EXPECT_THROW(OpenDataset((dir / "only_ok").string()), Error);  // no NG/
  fs::create_directories(dir / "empty/OK");
  fs::create_directories(dir / "empty/NG");
  EXPECT_THROW(OpenDataset((dir / "empty").string()), Error);
  fs::create_directories(dir / "nothing/xyz");
  EXPECT_THROW(OpenDataset((dir / "nothing").string()), Error);
  // Training needs both classes.
  WritePng(dir / "one_class/OK/a.png", Solid(1));
  WritePng(dir / "one_class/OK/b.png", Solid(1));
  fs::create_directories(dir / "one_class/NG");
  EXPECT_THROW(SplitTrainVal(OpenDataset((dir / "one_class").string()), 0, 0.2), Error);
}

TEST(OpenDataset, ImageFolderWithSplitsAsFlawforgeWritesIt) {
  ScratchDir dir;
  for (const char* split : {"train", "val", "test"}) {
    for (int i = 0; i < 3; ++i) {
      WritePng(dir / "imagefolder" / split / "OK" / ("o" + std::to_string(i) + ".png"), Solid(1));
      WritePng(dir / "imagefolder" / split / "NG" / ("n" + std::to_string(i) + ".png"), Solid(9));
    }
  }
  const Dataset ds = OpenDataset(dir.path().string());
  EXPECT_EQ(ds.layout, "imagefolder_splits");
  EXPECT_EQ(ds.items.size(), 18u);
  const TrainValSplit s = SplitTrainVal(ds, 1, 0.2);
  EXPECT_EQ(s.train.size(), 6u);
  EXPECT_EQ(s.val.size(), 6u);
  for (const auto& it : s.val) EXPECT_EQ(it.split, "val");
  const auto test = TestItems(ds);
  EXPECT_EQ(test.size(), 6u);
  for (const auto& it : test) EXPECT_EQ(it.split, "test");
}

TEST(OpenDataset, MvtecLayoutAndDeterministicHoldOut) {
  ScratchDir dir;
  for (int i = 0; i < 10; ++i)
    WritePng(dir / "mvtec/train/good" / (std::to_string(i) + ".png"), Solid(1));
  for (int i = 0; i < 5; ++i)
    WritePng(dir / "mvtec/test/good" / (std::to_string(i) + ".png"), Solid(1));
  for (int i = 0; i < 5; ++i)
    WritePng(dir / "mvtec/test/dent" / (std::to_string(i) + ".png"), Solid(9));
  WritePng(dir / "mvtec/ground_truth/dent/0_mask.png", Solid(255, 8, CV_8UC1));
  const Dataset ds = OpenDataset(dir.path().string());
  EXPECT_EQ(ds.layout, "mvtec");
  ASSERT_EQ(ds.items.size(), 20u);  // masks are not items
  EXPECT_EQ(ClassCounts(ds.items)[1], 5);
  EXPECT_EQ(TestItems(ds).size(), 10u);
  // test/<defect>/ names the type; ground_truth/<defect>/NAME_mask.png is the mask.
  for (const auto& it : ds.items) {
    if (it.label == 0) {
      EXPECT_TRUE(it.types.empty()) << it.name;
      continue;
    }
    EXPECT_EQ(it.types, std::vector<std::string>{"dent"}) << it.name;
    EXPECT_EQ(it.mask_paths.size(), it.name == "test/dent/0.png" ? 1u : 0u) << it.name;
  }
  const TrainValSplit a = SplitTrainVal(ds, 5, 0.2), b = SplitTrainVal(ds, 5, 0.2);
  ASSERT_EQ(a.val.size(), 4u);  // 3 of 15 OK, 1 of 5 NG
  EXPECT_EQ(ClassCounts(a.val)[1], 1);
  EXPECT_EQ(a.train.size(), 16u);
  for (size_t i = 0; i < a.val.size(); ++i) EXPECT_EQ(a.val[i].name, b.val[i].name);
  bool differs = false;
  for (uint64_t seed = 6; seed < 12 && !differs; ++seed) {
    const TrainValSplit c = SplitTrainVal(ds, seed, 0.2);
    for (size_t i = 0; i < c.val.size(); ++i) differs |= c.val[i].name != a.val[i].name;
  }
  EXPECT_TRUE(differs);
}

TEST(LoadInput, SixteenBitColourAndGrey) {
  ScratchDir dir;
  cv::Mat m(4, 4, CV_16UC3, cv::Scalar(1000, 30000, 65535));  // BGR
  WritePng(dir / "n.png", m);
  Item it;
  it.path = (dir / "n.png").string();
  const cv::Mat in = LoadInput(it, MakeInputSpec(4, 3, true));
  ASSERT_EQ(in.type(), CV_32FC3);
  const cv::Vec3f p = in.at<cv::Vec3f>(1, 2);
  EXPECT_FLOAT_EQ(p[0], 1.0f);  // R
  EXPECT_NEAR(p[1], 30000.0 / 65535.0, 1e-6);
  EXPECT_NEAR(p[2], 1000.0 / 65535.0, 1e-6);
  // Resizing.
  EXPECT_EQ(LoadInput(it, MakeInputSpec(9, 3, false)).size(), cv::Size(9, 9));
  // Grey to 3 channels is replicated; colour to 1 channel is an error.
  WritePng(dir / "g.png", Solid(51, 4, CV_8UC1));
  it.path = (dir / "g.png").string();
  const cv::Mat g = LoadInput(it, MakeInputSpec(4, 3, false));
  EXPECT_NEAR(g.at<cv::Vec3f>(0, 0)[2], 0.2, 1e-6);
  it.path = (dir / "n.png").string();
  EXPECT_THROW(LoadInput(it, MakeInputSpec(4, 1, false)), Error);
  // Unreadable image.
  WriteFileAtomic(dir / "bad.png", "not a png");
  it.path = (dir / "bad.png").string();
  EXPECT_THROW(LoadInput(it, MakeInputSpec(4, 3, false)), Error);
}

TEST(LoadInput, PerImageNormalisationUsesTheWholeImagesStatistics) {
  ScratchDir dir;
  // A grey ramp and the same ramp at a third of the exposure: alike after
  // per-image normalisation (up to the floor on the standard deviation).
  cv::Mat bright(8, 12, CV_8UC1), dim;
  for (int y = 0; y < bright.rows; ++y) {
    for (int x = 0; x < bright.cols; ++x)
      bright.at<uint8_t>(y, x) = static_cast<uint8_t>(60 + 15 * x);
  }
  bright.convertTo(dim, CV_8UC1, 1.0 / 3.0);
  WritePng(dir / "bright.png", bright);
  WritePng(dir / "dim.png", dim);
  const InputSpec spec = MakeInputSpec(4, 1, false, /*per_image=*/true);
  EXPECT_TRUE(spec.per_image);
  EXPECT_FLOAT_EQ(spec.mean[0], 0.5f);
  EXPECT_FLOAT_EQ(spec.std[0], kImageNormScale);
  Item it;
  it.path = (dir / "bright.png").string();
  it.crop = cv::Rect(8, 2, 4, 4);  // a tile at the bright end
  const cv::Mat in = LoadInput(it, spec);
  // Element = 0.5 + scale * (v - m) / (s + floor), m and s of the whole image.
  cv::Scalar m, sd;
  cv::meanStdDev(bright, m, sd);
  const double v = bright.at<uint8_t>(3, 9) / 255.0;
  const double want = 0.5 + kImageNormScale * (v - m[0] / 255.0) / (sd[0] / 255.0 + kImageStdFloor);
  EXPECT_NEAR(in.at<float>(1, 1), want, 1e-5);
  EXPECT_GT(in.at<float>(1, 1),
            0.5f);  // brighter than the image's mean, though the tile is uniform-ish
  it.path = (dir / "dim.png").string();
  const cv::Mat in_dim = LoadInput(it, spec);
  // Without the floor both would be equal; with it the dim one is flatter, by less than a third.
  EXPECT_GT(in_dim.at<float>(1, 1), 0.5f);
  EXPECT_GT(in_dim.at<float>(1, 1) - 0.5f, 0.5f * (in.at<float>(1, 1) - 0.5f));
  // Normal maps are never normalised per image.
  EXPECT_FALSE(MakeInputSpec(4, 3, true, true).per_image);
}

TEST(BatchLoader, FillsNormalisedChwAndRepeatsOnAnyThreadCount) {
  ScratchDir dir;
  std::vector<Item> items;
  for (int i = 0; i < 6; ++i) {
    cv::Mat m(5, 5, CV_8UC3);
    cv::randu(m, 0, 255);
    WritePng(dir / (std::to_string(i) + ".png"), m);
    Item it;
    it.path = (dir / (std::to_string(i) + ".png")).string();
    items.push_back(it);
  }
  const InputSpec spec = MakeInputSpec(5, 3, false);
  BatchLoader one(items, spec, 1, 1 << 20), two(items, spec, 2, 0);
  const std::vector<int64_t> idx = {3, 1, 3, 5};
  Augment a;
  a.vflip = true;
  const std::vector<Augment> aug = {a, {}, {}, a};
  std::vector<float> b1(idx.size() * one.item_floats()), b2(b1.size()), b3(b1.size());
  one.Fill(idx, aug, b1.data());
  one.Fill(idx, aug, b3.data());  // from the cache
  two.Fill(idx, aug, b2.data());
  EXPECT_EQ(b1, b2);
  EXPECT_EQ(b1, b3);
  // Item 1, unaugmented: element (c, y, x) = (v - mean[c]) / std[c].
  const cv::Mat in = LoadInput(items[1], spec);
  const float* p = b1.data() + one.item_floats();
  EXPECT_FLOAT_EQ(p[2 * 25 + 3 * 5 + 4], (in.at<cv::Vec3f>(3, 4)[2] - spec.mean[2]) / spec.std[2]);
}

TEST(OpenDataset, FlawforgeManifestWithDepthsAndNormalMaps) {
  ScratchDir dir;
  dataset::DatasetMeta meta;
  meta.flawforge_version = "test";
  meta.recipe_name = "r.yaml";
  meta.recipe_text = "patches: {size: 4, depth_bins_um: [5, 20]}\n";
  meta.generator = "optical";
  meta.count = 1;
  dataset::SampleRecord r;
  r.index = 0;
  r.split = "train";
  r.width = 8;
  r.height = 4;
  r.channels = 3;
  r.bit_depth = 16;
  r.image_path = "samples/00000/00000000_image.png";
  cv::Mat full(4, 8, CV_16UC3, cv::Scalar::all(30000));
  WritePng(dir / r.image_path, full);
  r.files.push_back({r.image_path, "x", 1});
  dataset::PatchRecord ok, ng;
  ok.index = 0;
  ok.rect = cv::Rect(0, 0, 4, 4);
  ok.label = "OK";
  ng.index = 1;
  ng.rect = cv::Rect(4, 0, 4, 4);
  ng.label = "NG";
  ng.max_depth_um = 12.5;
  ng.types = {"pit"};
  r.patches = {ok, ng};
  for (const char* type : {"scratch", "pit", "pit"}) {
    dataset::DefectRecord d;
    d.instance = static_cast<int>(r.defects.size());
    d.type = type;
    d.max_depth_um = 10.0 + static_cast<double>(r.defects.size());
    r.defects.push_back(d);
  }
  for (const char* mask :
       {"samples/00000/00000000_mask_00.png", "samples/00000/00000000_mask_01.png"}) {
    r.files.push_back({mask, "z", 1});
  }
  // The NG patch was written by the ImageFolder writer; the OK one is cropped.
  const std::string ng_rel = "imagefolder/train/NG/00000000_p001.png";
  WritePng(dir / ng_rel, cv::Mat(4, 4, CV_16UC3, cv::Scalar::all(60000)));
  r.files.push_back({ng_rel, "y", 1});
  dataset::WriteManifest(dir.path(), meta, {r}, {});
  for (const std::string which : {"manifest.sqlite", "manifest.jsonl"}) {
    const Dataset ds = OpenDataset((dir / which).string());
    EXPECT_EQ(ds.layout, "manifest");
    EXPECT_TRUE(ds.normal_map || which == "manifest.jsonl");
    ASSERT_EQ(ds.items.size(), 2u);
    EXPECT_EQ(ds.items[0].label, 0);
    EXPECT_EQ(ds.items[0].crop, cv::Rect(0, 0, 4, 4));
    EXPECT_EQ(ds.items[1].label, 1);
    EXPECT_DOUBLE_EQ(ds.items[1].depth_um, 12.5);
    EXPECT_EQ(ds.items[1].name, ng_rel);
    EXPECT_TRUE(std::isnan(ds.items[0].depth_um));
    const cv::Mat in = LoadInput(ds.items[1], MakeInputSpec(4, 3, true));
    EXPECT_NEAR(in.at<cv::Vec3f>(0, 0)[0], 60000.0 / 65535.0, 1e-6);
  }
  const Dataset ds = OpenDataset(dir.path().string());
  EXPECT_TRUE(ds.normal_map);  // params say nothing, the meta says optical
  EXPECT_EQ(ds.items[1].types, std::vector<std::string>{"pit"});
  // Whole images, for tiling: one item per sample with its masks and types.
  const Dataset whole = OpenDataset(dir.path().string(), /*whole_images=*/true);
  ASSERT_EQ(whole.items.size(), 1u);
  EXPECT_EQ(whole.items[0].name, r.image_path);
  EXPECT_EQ(whole.items[0].label, 1);
  EXPECT_DOUBLE_EQ(whole.items[0].depth_um, 12.0);
  EXPECT_EQ(whole.items[0].types, (std::vector<std::string>{"pit", "scratch"}));
  ASSERT_EQ(whole.items[0].mask_paths.size(), 2u);
  EXPECT_EQ(fs::path(whole.items[0].mask_paths[1]).filename(), "00000000_mask_01.png");
  const std::vector<double> want = {0, 5, 20, std::numeric_limits<double>::infinity()};
  EXPECT_EQ(ds.depth_edges_um, want);
}

}  // namespace
}  // namespace flawforge::learn
