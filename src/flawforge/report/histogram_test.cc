#include "flawforge/report/histogram.h"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <numeric>

namespace flawforge::report {
namespace {

// Sum of the data-n attributes of an SVG.
int64_t SumOfDataN(const std::string& svg, int* bars) {
  int64_t sum = 0;
  *bars = 0;
  for (size_t p = 0; (p = svg.find("data-n=\"", p)) != std::string::npos; ++p) {
    sum += std::stoll(svg.substr(p + 8));
    ++*bars;
  }
  return sum;
}

TEST(Histogram, SharedBinsCountEveryFiniteValue) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  HistogramSeries a{"synthetic", {0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, nan}, "bar"};
  HistogramSeries b{"real", {5, 20}, "bar-real"};
  HistogramSpec spec;
  spec.bins = 4;
  const HistogramBins h = BinSeries({a, b}, spec);
  ASSERT_EQ(h.edges.size(), 5u);
  EXPECT_DOUBLE_EQ(h.edges.front(), 0.0);
  EXPECT_DOUBLE_EQ(h.edges.back(), 20.0);
  EXPECT_EQ(h.counts[0], (std::vector<int64_t>{5, 5, 1, 0}));
  EXPECT_EQ(h.counts[1], (std::vector<int64_t>{0, 1, 0, 1}));  // 20 is on the last edge
  int bars = 0;
  const std::string svg = HistogramSvg({a, b}, spec);
  EXPECT_EQ(SumOfDataN(svg, &bars), 13);
  EXPECT_EQ(bars, 8);
  EXPECT_NE(svg.find("synthetic (11)"), std::string::npos);
  EXPECT_NE(svg.find("real (2)"), std::string::npos);
}

TEST(Histogram, LogAxisLeavesOutNonPositiveValues) {
  HistogramSpec spec;
  spec.bins = 3;
  spec.log_x = true;
  const HistogramBins h = BinSeries({{"area", {0, -1, 1, 10, 100, 1000}, "bar"}}, spec);
  ASSERT_EQ(h.edges.size(), 4u);
  EXPECT_DOUBLE_EQ(h.edges[1], 1.0);  // log10
  EXPECT_EQ(h.counts[0], (std::vector<int64_t>{1, 1, 2}));
  EXPECT_NE(HistogramSvg({{"area", {1, 10, 100, 1000}, "bar"}}, spec).find(">1000<"),
            std::string::npos);
  // Under two decades, ticks at 1, 2, 5 x 10^k.
  const std::string fine = HistogramSvg({{"elongation", {1, 3, 30}, "bar"}}, spec);
  for (const char* tick : {">1<", ">2<", ">5<", ">10<", ">20<"}) {
    EXPECT_NE(fine.find(tick), std::string::npos) << tick;
  }
}

TEST(Histogram, OneValueAndNoValues) {
  HistogramSpec spec;
  const HistogramBins one = BinSeries({{"x", {3, 3, 3}, "bar"}}, spec);
  ASSERT_EQ(one.counts.size(), 1u);
  EXPECT_EQ(one.counts[0], (std::vector<int64_t>{3}));
  EXPECT_TRUE(BinSeries({{"x", {}, "bar"}}, spec).edges.empty());
  EXPECT_NE(HistogramSvg({{"x", {}, "bar"}}, spec).find("no values"), std::string::npos);
}

}  // namespace
}  // namespace flawforge::report
