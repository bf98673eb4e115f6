#include "flawforge/metrics/visibility.h"

#include <gtest/gtest.h>

#include <cmath>

namespace flawforge::metrics {
namespace {

TEST(VisibilityWarning, OnlyBelowThePointSeven) {
  const auto w = VisibilityWarning(0.54);
  ASSERT_TRUE(w.has_value());
  EXPECT_NE(w->find("cannot see the defects"), std::string::npos) << *w;
  EXPECT_NE(w->find("0.540"), std::string::npos) << *w;
  EXPECT_NE(w->find("--tiles"), std::string::npos) << *w;
  EXPECT_TRUE(VisibilityWarning(0.6999).has_value());
  // Already tiled: the advice is smaller tiles, not tiles.
  const auto tiled = VisibilityWarning(0.5, /*tiled=*/true);
  ASSERT_TRUE(tiled.has_value());
  EXPECT_NE(tiled->find("smaller tiles"), std::string::npos) << *tiled;
  EXPECT_EQ(w->find("smaller tiles"), std::string::npos) << *w;
  EXPECT_FALSE(VisibilityWarning(kVisibleValAuroc).has_value());
  EXPECT_FALSE(VisibilityWarning(0.95).has_value());
  EXPECT_FALSE(VisibilityWarning(std::nan("")).has_value());
}

}  // namespace
}  // namespace flawforge::metrics
