#include "flawforge/util/registry.h"

#include <gtest/gtest.h>

#include <functional>

namespace flawforge {
namespace {

using IntFactory = std::function<int()>;

TEST(Registry, FindsRegisteredFactoriesAndListsNamesSorted) {
  Registry<IntFactory> registry("widget");
  EXPECT_TRUE(registry.Add("zeta", [] { return 26; }));
  EXPECT_TRUE(registry.Add("alpha", [] { return 1; }));
  EXPECT_EQ(registry.Names(), (std::vector<std::string>{"alpha", "zeta"}));
  EXPECT_TRUE(registry.Contains("zeta"));
  EXPECT_FALSE(registry.Contains("beta"));
  EXPECT_EQ(registry.Find("beta"), nullptr);
  EXPECT_EQ(registry.Get("zeta")(), 26);
  EXPECT_EQ(registry.kind(), "widget");
}

TEST(Registry, UnknownNameSuggestsTheClosestAndListsAll) {
  Registry<IntFactory> registry("widget");
  registry.Add("scratch", [] { return 1; });
  registry.Add("stain", [] { return 2; });
  try {
    registry.Get("scrach");
    FAIL() << "an unknown name must throw";
  } catch (const Error& e) {
    EXPECT_EQ(e.what_text(), "unknown widget 'scrach' (did you mean 'scratch'?)");
    EXPECT_EQ(e.fix(), "use one of scratch or stain");
  }
  // Nothing close: no suggestion, still the list.
  const Error far = registry.UnknownName("xylophone", "recipe.yaml:3:7");
  EXPECT_EQ(far.what_text(), "unknown widget 'xylophone'");
  EXPECT_EQ(far.where(), "recipe.yaml:3:7");
  EXPECT_EQ(far.fix(), "use one of scratch or stain");
}

TEST(Registry, DuplicateNameIsAnErrorNamingBothRegistrants) {
  Registry<IntFactory> registry("widget");
  registry.Add(
      "gear", [] { return 1; }, FF_REGISTRATION_SITE);
  const int first_line = __LINE__ - 1;
  // Add never throws: it runs in static initialisers.
  EXPECT_TRUE(registry.Add(
      "gear", [] { return 2; }, FF_REGISTRATION_SITE));
  const int second_line = __LINE__ - 1;
  registry.Add("cog", [] { return 3; });
  // Every use of the table afterwards fails, even of another name.
  EXPECT_THROW(registry.Get("cog"), InternalError);
  EXPECT_THROW(registry.Contains("gear"), InternalError);
  try {
    registry.Names();
    FAIL() << "a table with a duplicate must refuse to list its names";
  } catch (const InternalError& e) {
    const std::string text = e.what();
    EXPECT_NE(text.find("widget names registered twice"), std::string::npos) << text;
    EXPECT_NE(text.find("'gear' at util/registry_test.cc:" + std::to_string(first_line) +
                        " and at util/registry_test.cc:" + std::to_string(second_line)),
              std::string::npos)
        << text;
  }
}

TEST(Registry, DidYouMeanOnlyWhenSomethingIsClose) {
  EXPECT_EQ(DidYouMean("mvtc", {"coco", "imagefolder", "mvtec"}), " (did you mean 'mvtec'?)");
  EXPECT_EQ(DidYouMean("zzzzzzzz", {"coco", "mvtec"}), "");
  EXPECT_EQ(DidYouMean("coco", {}), "");
}

TEST(Registry, UnknownNameErrorTakesACustomFix) {
  const Error e = UnknownNameError("defect type", "pti", {"pit", "stain"}, "--map", "map it");
  EXPECT_EQ(e.what_text(), "unknown defect type 'pti' (did you mean 'pit'?)");
  EXPECT_EQ(e.where(), "--map");
  EXPECT_EQ(e.fix(), "map it");
}

}  // namespace
}  // namespace flawforge
