#include "flawforge/recipe/dict.h"

#include <gtest/gtest.h>

#include "flawforge/recipe/recipe.h"

namespace flawforge::recipe {
namespace {

TEST(Dict, TypedReadsAndDefaults) {
  const Dict d = Dict::Parse("n: 3\nx: 1.5\nb: true\ns: hello\nv: [1, 2]\nsub: {k: 2}\n", "t.yaml");
  EXPECT_EQ(d.GetInt("n", 0), 3);
  EXPECT_EQ(d.GetDouble("x", 0), 1.5);
  EXPECT_TRUE(d.GetBool("b", false));
  EXPECT_EQ(d.GetString("s", ""), "hello");
  EXPECT_EQ(d.GetDoubles("v", {}), (std::vector<double>{1, 2}));
  EXPECT_EQ(d.Child("sub").GetInt("k", 0), 2);
  EXPECT_EQ(d.GetInt("absent", 9), 9);
  EXPECT_NO_THROW(d.ReportUnused());
}

TEST(Dict, UnusedKeyNamesLocationAndNearestKey) {
  const Dict d = Dict::Parse("seed: 1\nsurface:\n  lights: []\n  ambeint: 0.2\n", "recipe.yaml");
  d.GetInt("seed", 0);
  const Dict s = d.Child("surface");
  s.Has("lights");
  s.GetDouble("ambient", 0.1);
  try {
    d.ReportUnused();
    FAIL() << "expected an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "recipe.yaml:4:3");
    EXPECT_NE(e.what_text().find("surface.ambeint"), std::string::npos) << e.what();
    EXPECT_NE(e.fix().find("did you mean 'ambient'"), std::string::npos) << e.what();
  }
}

TEST(Dict, WrongTypesAreErrors) {
  const Dict d = Dict::Parse("n: abc\nsub: 3\nlist: 4\n", "t.yaml");
  EXPECT_THROW(d.GetInt("n", 0), Error);
  EXPECT_THROW(d.GetDouble("n", 0), Error);
  EXPECT_THROW(d.Child("sub"), Error);
  EXPECT_THROW(d.ChildList("list"), Error);
}

TEST(Dict, EnumSuggestsNearest) {
  const Dict d = Dict::Parse("finish: brushd\n", "t.yaml");
  try {
    d.GetEnum("finish", "cast", {"brushed", "cast", "ground"});
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.what_text().find("did you mean 'brushed'"), std::string::npos);
    EXPECT_EQ(e.where(), "t.yaml:1:1");
  }
}

TEST(Dict, BadYamlGivesLineAndColumn) {
  try {
    Dict::Parse("a: 1\nb: [1, 2\n", "bad.yaml");
    FAIL();
  } catch (const Error& e) {
    EXPECT_NE(e.where().find("bad.yaml:"), std::string::npos);
  }
}

// YAML allows keys that are mappings or lists; a recipe's keys are words,
// checked once at parsing (found by tests/fuzz/capture_fuzz.cc: a rig file's
// `{a: 1, b}: 2` escaped as yaml-cpp's exception). Nesting and alias
// expansion are bounded.
TEST(Dict, KeysAreWordsAndTreesAreBounded) {
  auto message = [](const std::string& text) {
    try {
      const Dict d = Dict::Parse(text, "k.yaml");
      d.ReportUnused();
    } catch (const Error& e) {
      EXPECT_FALSE(e.fix().empty());
      return e.what_text() + " @ " + e.where();
    }
    return std::string("no error");
  };
  EXPECT_NE(message("a: 1\n{b: 1}: 2\n").find("a key is a mapping; keys are words @ k.yaml:2:1"),
            std::string::npos)
      << message("a: 1\n{b: 1}: 2\n");
  EXPECT_NE(message("lights:\n  - {[1, 2]: 3}\n").find("list"), std::string::npos);
  EXPECT_NE(message("a: " + std::string(100, '[') + std::string(100, ']') + "\n").find("deeper"),
            std::string::npos);
  // Ten levels of ten aliases each: 10^10 values once expanded.
  std::string bomb = "l0: &l0 [1, 1, 1, 1, 1, 1, 1, 1, 1, 1]\n";
  for (int i = 1; i < 10; ++i) {
    const std::string p = "*l" + std::to_string(i - 1);
    bomb += "l" + std::to_string(i) + ": &l" + std::to_string(i) + " [" + p;
    for (int k = 1; k < 10; ++k) bomb += ", " + p;
    bomb += "]\n";
  }
  EXPECT_NE(message(bomb).find("aliases"), std::string::npos) << message(bomb);
  EXPECT_NE(message("'{b: 1}': 2\n").find("unknown or unused key '{b: 1}'"), std::string::npos)
      << message("'{b: 1}': 2\n");
}

TEST(Dict, CheckedAddsFieldLocation) {
  const Dict d = Dict::Parse("a: 1\nsize: -4\n", "t.yaml");
  const int64_t size = d.GetInt("size", 1);
  d.GetInt("a", 0);
  try {
    d.Checked([&] { FF_CHECK_OPTION(size > 0, "size", "use a positive size"); });
    FAIL();
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "t.yaml:2:1");
    EXPECT_EQ(e.fix(), "use a positive size");
  }
}

TEST(Recipe, VersionIsRequiredAndChecked) {
  EXPECT_THROW(ParseRecipe("seed: 1\n", "r.yaml", ""), Error);
  EXPECT_THROW(ParseRecipe("version: 99\n", "r.yaml", ""), Error);
  const Recipe r = ParseRecipe("version: 1\nseed: 5\ncount: 12\n", "r.yaml", "");
  EXPECT_EQ(r.seed, 5u);
  EXPECT_EQ(r.count, 12);
  EXPECT_EQ(r.sha256.size(), 64u);
  EXPECT_THROW(ParseRecipe("version: 1\ncount: 0\n", "r.yaml", ""), Error);
}

TEST(Dict, ChoiceWeightsAreHonoured) {
  const Dict d = Dict::Parse(
      "count: {choice: {values: [0, 1], weights: [4, 1]}}\n"
      "kind: {choice: {values: [a, b], weights: [0, 1]}}\n",
      "r.yaml");
  EXPECT_DOUBLE_EQ(d.GetDist("count", 0.0).Mean(), 0.2);
  Rng rng(1, 0, Stream::kUser);
  const Distribution kind = d.GetLabelDist("kind", "a", {"a", "b"});
  for (int i = 0; i < 20; ++i) EXPECT_EQ(kind.SampleLabel(rng), "b");
}

}  // namespace
}  // namespace flawforge::recipe
