#include "flawforge/dataset/writer.h"

#include <gtest/gtest.h>

#include <algorithm>

namespace flawforge::dataset {
namespace {

// A writer registered the way a new plugin would be: it must not join the
// default set, so recipes without `writers:` keep their output.
class ExtraWriter : public Writer {
 public:
  std::string name() const override { return "test_extra"; }
  void WriteSample(const fs::path&, const SampleView&, SampleRecord*) const override {}
};

FF_REGISTER_WRITER("test_extra", [](const recipe::Dict&) -> std::unique_ptr<Writer> {
  return std::make_unique<ExtraWriter>();
});

std::vector<std::string> NamesOf(const std::vector<std::unique_ptr<Writer>>& writers) {
  std::vector<std::string> names;
  for (const auto& w : writers) names.push_back(w->name());
  return names;
}

TEST(Writers, RegistryHoldsTheBuiltInWritersOnce) {
  // Names() throws if any writer name was registered twice.
  const auto names = WriterNames();
  for (const auto& name : {"coco", "imagefolder", "mvtec", "test_extra"}) {
    EXPECT_NE(std::find(names.begin(), names.end(), name), names.end()) << name;
  }
}

TEST(Writers, DefaultSetIsFixedNotEveryRegisteredWriter) {
  EXPECT_EQ(DefaultWriterNames(), (std::vector<std::string>{"coco", "imagefolder", "mvtec"}));
  const recipe::Dict root = recipe::Dict::Parse("version: 1\n", "r.yaml");
  EXPECT_EQ(RecipeWriterNames(root), DefaultWriterNames());
  EXPECT_EQ(NamesOf(MakeWriters(root)), DefaultWriterNames());
}

TEST(Writers, RecipeSectionNamesTheWritersInNameOrder) {
  const recipe::Dict root =
      recipe::Dict::Parse("writers: {test_extra: {}, mvtec: {unit: sample}}\n", "r.yaml");
  EXPECT_EQ(NamesOf(MakeWriters(root)), (std::vector<std::string>{"mvtec", "test_extra"}));
  EXPECT_NO_THROW(root.ReportUnused());
  // An empty section writes no layout.
  EXPECT_TRUE(MakeWriters(recipe::Dict::Parse("writers: {}\n", "r.yaml")).empty());
}

TEST(Writers, UnknownWriterNamesTheKeyAndTheClosestWriter) {
  const recipe::Dict root = recipe::Dict::Parse("writers:\n  mvtc: {}\n", "r.yaml");
  try {
    MakeWriters(root);
    FAIL() << "an unknown writer must be an error";
  } catch (const Error& e) {
    EXPECT_EQ(e.where(), "r.yaml:2:3");
    EXPECT_NE(e.what_text().find("unknown writer 'mvtc' (did you mean 'mvtec'?)"),
              std::string::npos)
        << e.what();
    EXPECT_NE(e.fix().find("coco, imagefolder, mvtec or test_extra"), std::string::npos)
        << e.what();
  }
}

TEST(Writers, ExplicitNamesTakeOptionsFromTheRecipeOrDefaults) {
  const recipe::Dict root =
      recipe::Dict::Parse("writers: {imagefolder: {unit: sample}}\n", "r.yaml");
  // E.g. merge: names as recorded, options from the recipe where it has them.
  EXPECT_EQ(NamesOf(MakeWriters(root, {"coco", "imagefolder"})),
            (std::vector<std::string>{"coco", "imagefolder"}));
  EXPECT_NO_THROW(root.ReportUnused());
  EXPECT_THROW(MakeWriters(root, {"nonesuch"}), Error);
}

}  // namespace
}  // namespace flawforge::dataset
